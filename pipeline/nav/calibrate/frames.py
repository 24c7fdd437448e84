"""Frames of the verifier calibration: views of instances and rooms rendered with the navigation simulator
(ground truth places the camera and labels the frames), in-place scans, and one house's per-frame and
per-scan verifier scores (:func:`calibrate_house`)."""

from __future__ import annotations

import numpy as np
import pandas as pd
from tqdm import tqdm

from pipeline.errors import UserError


class FrameBank:
    """Rendered frames of one house, cached: views of instances and frames of rooms (ground truth is
    used to place the camera and to label, see module doc). Frames are :class:`pipeline.nav.sim.Observation`."""

    def __init__(self, sim, ccfg):
        self.sim, self.c = sim, ccfg
        rr, cc = np.nonzero(sim.navigable)
        self.cells_rc = np.stack([rr, cc], 1)                       # [C, 2]
        self.cell_x, self.cell_z = sim.grid.to_world(rr, cc)       # [C] metres
        self.inst = {int(i.instance_id): i for i in sim.house.instances}
        self.room_index = {r.name: r.index for r in sim.house.rooms}
        self.rng = np.random.default_rng(int(ccfg.seed))
        self._views: dict[int, list] = {}
        self._rooms: dict[int, list] = {}
        self.n_rendered = 0

    def _observe(self, x, z, yaw):
        self.sim.reset(float(x), float(z), float(yaw))
        self.n_rendered += 1
        return self.sim.observe()

    def views(self, iid: int) -> list:
        """Up to ``pos_frames`` views of instance ``iid`` (see module doc), nearest candidates in random order."""
        if iid not in self._views:
            from pipeline.nav.planner import yaw_towards

            c = self.inst[iid].center
            d = np.hypot(self.cell_x - c[0], self.cell_z - c[2])
            ok = np.nonzero((d >= float(self.c.dist_min_m)) & (d <= float(self.c.dist_max_m)))[0]
            ok = self.rng.permutation(ok)[: int(self.c.tries)]
            out = []
            for i in ok:
                x, z = self.cell_x[i], self.cell_z[i]
                obs = self._observe(x, z, yaw_towards(x, z, c[0], c[2]))
                if float((obs.instance == iid).mean()) >= float(self.c.min_visible_frac):
                    out.append(obs)
                    if len(out) >= max(int(self.c.pos_frames), 1):
                        break
            self._views[iid] = out
        return self._views[iid]

    def scan(self, x: float, z: float, yaw0: float, turns: int) -> list:
        """The frames of an in-place scan as the agent makes it: ``turns`` left turns from heading ``yaw0``
        (frame k at ``yaw0 + k * turn_deg``, k = 1..turns; the last one faces ``yaw0`` again)."""
        turn = float(self.sim.turn_deg)
        return [self._observe(x, z, float(yaw0) + turn * k) for k in range(1, int(turns) + 1)]

    def room(self, name: str) -> list:
        """Up to ``tries`` frames from random navigable cells of room ``name`` at random headings."""
        k = self.room_index.get(name, -1)
        if k not in self._rooms:
            rm = self.sim.house.room_map[self.cells_rc[:, 0], self.cells_rc[:, 1]] == k
            ok = self.rng.permutation(np.nonzero(rm)[0])[: int(self.c.tries)]
            turn = float(self.sim.turn_deg)
            n_head = max(int(round(360.0 / turn)), 1)
            self._rooms[k] = [self._observe(self.cell_x[i], self.cell_z[i], turn * int(self.rng.integers(n_head)))
                              for i in ok]
        return self._rooms[k]


def goal_frames(bank: FrameBank, goal, ccfg) -> tuple[list, list]:
    """([(obs, viewed instance id)] positives, [(obs, kind, viewed instance id)] negatives) of one goal row."""
    targets = [int(i) for i in np.asarray(goal["instance_ids"]).reshape(-1) if int(i) in bank.inst]
    tset = set(targets)
    pos, lists = [], [[(o, t) for o in bank.views(t)] for t in targets]
    for k in range(max((len(v) for v in lists), default=0)):      # round robin over the targets
        pos += [v[k] for v in lists if k < len(v)]
    pos = pos[: int(ccfg.pos_frames)]
    if not targets:
        return pos, []

    def clean(obs) -> bool:
        return float(np.isin(obs.instance, targets).mean()) <= float(ccfg.max_target_frac)

    tc = np.stack([bank.inst[t].center for t in targets])          # [T, 3]
    cat = str(goal["category"])
    others = [i for i in bank.inst.values() if not i.is_structure and i.category != cat and int(i.instance_id) not in tset]
    others.sort(key=lambda i: (float(np.min(np.hypot(tc[:, 0] - i.center[0], tc[:, 2] - i.center[2]))), i.instance_id))
    neg = []
    for o in others:
        if len(neg) >= int(ccfg.neg_instances):
            break
        v = next((f for f in bank.views(int(o.instance_id)) if clean(f)), None)
        if v is not None:
            neg.append((v, "other", int(o.instance_id)))
    room = [f for f in bank.room(bank.inst[targets[0]].room) if clean(f)][: int(ccfg.room_frames)]
    neg += [(f, "room", -1) for f in room]
    return pos, neg


def goal_scans(bank: FrameBank, goal, ccfg, turns: int, wrong_m: float) -> list[tuple]:
    """[(frames, positive, kind, viewed instance id)] scans of one goal row (frames in scan order).
    Positives: ``scan_pos`` scans from target views (the arrival heading faces the target, as when the
    agent drives to a candidate at it). Negatives: scans from views of the nearest other-category
    instances whose centre lies farther than ``wrong_m`` (``nav.indexing_m``: a wrong candidate) from
    every target, kept only when no frame shows ``min_visible_frac`` of target pixels (up to ``scan_neg``)."""
    from pipeline.nav.planner import yaw_towards

    targets = [int(i) for i in np.asarray(goal["instance_ids"]).reshape(-1) if int(i) in bank.inst]
    if not targets:
        return []
    tset = set(targets)
    out = []
    views = [(o, t) for t in targets for o in bank.views(t)]
    for obs, t in views[: int(ccfg.scan_pos)]:
        x, z, c = float(obs.c2w[0, 3]), float(obs.c2w[2, 3]), bank.inst[t].center
        out.append((bank.scan(x, z, yaw_towards(x, z, c[0], c[2]), turns), True, "target", t))
    tc = np.stack([bank.inst[t].center for t in targets])                      # [T, 3]
    cat = str(goal["category"])

    def dist(i):
        return float(np.min(np.hypot(tc[:, 0] - i.center[0], tc[:, 2] - i.center[2])))

    others = [i for i in bank.inst.values() if not i.is_structure and i.category != cat
              and int(i.instance_id) not in tset and dist(i) > float(wrong_m)]
    others.sort(key=lambda i: (dist(i), i.instance_id))
    n_neg = 0
    for o in others:
        if n_neg >= int(ccfg.scan_neg):
            break
        v = next(iter(bank.views(int(o.instance_id))), None)
        if v is None:
            continue
        x, z = float(v.c2w[0, 3]), float(v.c2w[2, 3])
        frames = bank.scan(x, z, yaw_towards(x, z, o.center[0], o.center[2]), turns)
        if max(float(np.isin(f.instance, targets).mean()) for f in frames) >= float(ccfg.min_visible_frac):
            continue                                                           # the target is in sight: no clean negative
        out.append((frames, False, "other", int(o.instance_id)))
        n_neg += 1
    return out


def instance_labels(instance: np.ndarray) -> np.ndarray:
    """[H, W] int mask labels 0..M-1 (-1 = no instance) of the simulator's instance buffer [H, W]: one mask
    per visible instance, structures (walls, floors) included, as a perfect segmenter would cut the frame.
    Reads ground truth: the calibration's segmenter ceiling, never the agent's input."""
    inst = np.asarray(instance)
    labels = np.full(inst.shape, -1, np.int64)
    ok = inst >= 0
    if ok.any():
        labels[ok] = np.unique(inst[ok], return_inverse=True)[1].reshape(-1)
    return labels


def calibrate_house(cfg, arts, progress: bool = True) -> tuple[pd.DataFrame, dict, pd.DataFrame]:
    """Per-frame scores of every goal of one house (rows: house-independent columns of the module doc),
    the house's ORB keypoint counts {frames: [..], pictures: [..]} and its scan table (one row per scan
    frame: ``scan``, ``frame`` 1..scan_turns, the scores and whether the frame's matched pixels lie on a
    target, ``sensor_on_target`` / ``orb_on_target``; :func:`goal_scans`). Beside the verifier's scores,
    ``sensor_instance`` (and ``sensor_instance_on_target``) is the same best-mask cosine over the frame's
    instance masks (:func:`instance_labels`, ground truth): the ceiling a perfect segmenter would give the
    sensor, so the report can say whether the masks or the features limit the verifier."""
    from omegaconf import OmegaConf

    from pipeline.eval.localize import encode_goals, one_blas_thread
    from pipeline.nav.run import build_sim
    from pipeline.nav.verify import GoalQuery, Verifier, orb_keypoints
    from pipeline.perception import build_encoder, build_segmenter
    from pipeline.perception import reads_ground_truth as perception_gt

    perc, ccfg = cfg.perception, cfg.nav.calibrate
    if perception_gt(segmenter=perc.segmenter, encoder=perc.encoder):
        raise UserError(f"perception.segmenter={perc.segmenter} / encoder={perc.encoder} read the simulator's instance "
                        "buffer; the verifier works from pixels only: use perception=default or fast")
    goals_art = arts["goals"]
    goals = goals_art.table("goals")
    gimg = goals_art.zarr("goal_images") if (goals_art.path / "goal_images.zarr").exists() else None
    sim = build_sim(cfg.scene, cfg.explore)
    segmenter, encoder = build_segmenter(perc, intrinsics=sim.intrinsics), build_encoder(perc)
    with one_blas_thread():                        # as the localize stage encodes
        enc = encode_goals(goals, gimg, encoder, str(cfg.localize.object_template))
    emb = dict(zip(enc.goal_ids, enc.embedding))
    g = goals[goals["goal_id"].isin(list(emb))]
    if int(ccfg.max_goals) > 0:
        g = g.head(int(ccfg.max_goals))
    base = OmegaConf.to_container(cfg.nav.verify, resolve=True)
    ver = {m: Verifier(segmenter, encoder, OmegaConf.create({**base, "image_mode": m})) for m in ("orb", "embedding")}
    bank = FrameBank(sim, ccfg)
    scan_bank = FrameBank(sim, ccfg)              # its own sampling, so the scans leave the frame study's draws alone
    rows, kp_frames, kp_pics, seen, scan_rows, n_scans = [], [], [], set(), [], 0
    for _, goal in tqdm(g.iterrows(), total=len(g), desc=f"calibrate {cfg.scene.name}", disable=not progress):
        gid, mod = str(goal["goal_id"]), str(goal["modality"])
        picture = np.asarray(gimg["rgb"][int(goal["image_index"])]) if mod == "image" else None
        q = GoalQuery(gid, mod, emb[gid], picture)
        pos, neg = goal_frames(bank, goal, ccfg)
        if mod == "image":
            kp_pics.append(len(orb_keypoints(picture, cfg.nav.verify)[0]))
        labelled = [(o, True, "target", i) for o, i in pos] + [(o, False, k, i) for o, k, i in neg]
        if not pos:
            rows.append({"goal_id": gid, "modality": mod, "category": str(goal["category"]), "positive": True,
                         "kind": "none", "viewed_instance": -1, "sensor": np.nan, "orb_inliers": np.nan,
                         "sensor_instance": np.nan})
            continue
        for obs, label, kind, iid in labelled:
            r = {"goal_id": gid, "modality": mod, "category": str(goal["category"]), "positive": label, "kind": kind,
                 "viewed_instance": iid, "cam_x": float(obs.c2w[0, 3]), "cam_z": float(obs.c2w[2, 3])}
            r["sensor_instance"] = ver["embedding"].score_masks(obs.rgb, obs.depth, instance_labels(obs.instance),
                                                                 q.embedding, 0.0).score
            if mod == "image":
                r["sensor"] = ver["embedding"].check(obs.rgb, obs.depth, q).score
                r["orb_inliers"] = ver["orb"].check(obs.rgb, obs.depth, q).score
                if id(obs) not in seen:
                    seen.add(id(obs))
                    kp_frames.append(len(orb_keypoints(obs.rgb, cfg.nav.verify)[0]))
            else:
                r["sensor"] = ver["orb"].check(obs.rgb, obs.depth, q).score     # object / text: the sensor path
                r["orb_inliers"] = np.nan
            rows.append(r)
        for obs_list, label, kind, iid in goal_scans(scan_bank, goal, ccfg, int(cfg.nav.scan_turns), float(cfg.nav.indexing_m)):
            targets = np.asarray(goal["instance_ids"]).reshape(-1).astype(int)
            for k, obs in enumerate(obs_list, start=1):
                r = {"goal_id": gid, "modality": mod, "scan": n_scans, "frame": k, "positive": label, "kind": kind,
                     "viewed_instance": iid, "cam_x": float(obs.c2w[0, 3]), "cam_z": float(obs.c2w[2, 3]),
                     "target_frac": float(np.isin(obs.instance, targets).mean())}
                paths = (("embedding", "sensor"), ("orb", "orb_inliers")) if mod == "image" else (("orb", "sensor"),)
                r["orb_inliers"], r["orb_on_target"] = np.nan, False
                for mode, col in paths:
                    v = ver[mode].check(obs.rgb, obs.depth, q)
                    r[col] = v.score
                    hit = v.pixels is not None and bool(np.isin(obs.instance[v.pixels], targets).mean() >= 0.5)
                    r["sensor_on_target" if col == "sensor" else "orb_on_target"] = hit
                v = ver["embedding"].score_masks(obs.rgb, obs.depth, instance_labels(obs.instance), q.embedding, 0.0)
                r["sensor_instance"] = v.score
                r["sensor_instance_on_target"] = v.pixels is not None and bool(np.isin(obs.instance[v.pixels], targets).mean() >= 0.5)
                scan_rows.append(r)
            n_scans += 1
    df = pd.DataFrame(rows)
    return (df, {"frames": kp_frames, "pictures": kp_pics, "n_rendered": bank.n_rendered + scan_bank.n_rendered},
            pd.DataFrame(scan_rows))


def replay_view(cfg, cam_x: float, cam_z: float, iid: int):
    """The frame a recorded positive / "other" row was scored on (the simulator is deterministic): the
    camera at (cam_x, cam_z) facing instance ``iid``. For tests that compare with a direct verifier call."""
    from pipeline.nav.planner import yaw_towards
    from pipeline.nav.run import build_sim

    sim = build_sim(cfg.scene, cfg.explore)
    c = next(i for i in sim.house.instances if int(i.instance_id) == int(iid)).center
    sim.reset(cam_x, cam_z, yaw_towards(cam_x, cam_z, c[0], c[2]))
    return sim.observe(), sim
