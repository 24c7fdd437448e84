"""The dev-house calibration study of the navigation verifier (issue #21, items 3 and 7).

``python -m pipeline.nav.calibrate [houses=2,3,4] [scene=eval_house] [out=DIR] [overrides ...]``
(``make calibrate-verify ARGS=...``) runs or reuses the ``goals`` stage of each dev house (default: the
study houses of ``conf/tune/lagmemo.yaml``; other seeds are refused) and, for every goal, renders RGB-D
frames with the navigation simulator (:class:`pipeline.nav.sim.ProceduralSim`, the exploration's sensor
at the scene's resolution):

* **positives**: up to ``nav.calibrate.pos_frames`` views of the goal's target instances, from navigable
  cells ``dist_min_m``-``dist_max_m`` from an instance's centre (ground plane), facing it, in which the
  instance covers at least ``min_visible_frac`` of the pixels;
* **negatives**: one such view of each of the ``neg_instances`` nearest instances of other categories
  (nearest to a target), and ``room_frames`` frames of the first target's room from random navigable
  cells and headings; a negative shows at most ``max_target_frac`` target pixels.

Ground truth (instances, instance buffers, rooms) only places the camera and labels the frames: a
scorer-side calibration that feeds nothing to any method at run time except the thresholds it picks.
The scores are the verifier's own, computed exactly as the agent computes them: ``Verifier.check`` of
:mod:`pipeline.nav.verify` on the frame, with the goal embedding :func:`pipeline.eval.localize.encode_goals`
makes for ``localize`` (object / text: the best eligible mask's cosine; image: the RANSAC inlier count with
``image_mode=orb`` and the mask cosine with the goal picture's embedding with ``image_mode=embedding``).

Per modality and score: ROC AUC (:func:`roc_auc`), the threshold that maximises balanced accuracy
(:func:`best_threshold`; ties go to the lower threshold) and TPR / FPR there. The verifier has one
threshold for object and text goals (``text_threshold``): it is chosen on their pooled frames. The image
mode is the one with the higher AUC (a tie keeps ``orb``). Writes ``verify_calibration.{json,md}`` and
the per-frame scores ``verify_calibration.parquet`` to ``benchmarks/results/`` (``out=DIR`` elsewhere).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from pipeline.errors import UserError
from pipeline.nav.config import SCAN_DECISIONS as SCAN_RULES

REPO = Path(__file__).resolve().parents[2]
DEFAULT_OUT = REPO / "benchmarks" / "results"
CLI_OPTS = ("houses", "out", "scene")
THRESHOLD_DECIMALS = 4    # thresholds written to the config are rounded down to this many decimals



# -- statistics ---------------------------------------------------------------------------------------

def roc_auc(pos, neg) -> float:
    """Area under the ROC curve = P(positive score > negative score) + 0.5 P(equal) (Mann-Whitney U over
    mid-ranks of the pooled scores). NaN when either side is empty."""
    pos, neg = np.asarray(pos, np.float64).ravel(), np.asarray(neg, np.float64).ravel()
    p, n = len(pos), len(neg)
    if p == 0 or n == 0:
        return float("nan")
    allv = np.concatenate([pos, neg])
    u, inv, counts = np.unique(allv, return_inverse=True, return_counts=True)
    upper = np.cumsum(counts)                       # 1-based rank of the last member of each tie group
    mid = upper - (counts - 1) / 2.0                # mid-rank of each tie group
    r_pos = mid[inv[:p]].sum()
    return float((r_pos - p * (p + 1) / 2.0) / (p * n))


def rates(pos, neg, t: float) -> tuple[float, float]:
    """(TPR, FPR) of the rule "accept when score >= t"."""
    pos, neg = np.asarray(pos, np.float64), np.asarray(neg, np.float64)
    tpr = float((pos >= t).mean()) if len(pos) else float("nan")
    fpr = float((neg >= t).mean()) if len(neg) else float("nan")
    return tpr, fpr


def best_threshold(pos, neg) -> tuple[float, float, float, float]:
    """(threshold, balanced accuracy, TPR, FPR) of the rule "accept when score >= t" that maximises the
    balanced accuracy (TPR + 1 - FPR) / 2 over the observed scores as thresholds; ties go to the lowest."""
    pos, neg = np.asarray(pos, np.float64).ravel(), np.asarray(neg, np.float64).ravel()
    if len(pos) == 0 or len(neg) == 0:
        return float("nan"), float("nan"), float("nan"), float("nan")
    cand = np.unique(np.concatenate([pos, neg]))                 # ascending
    ps, ns = np.sort(pos), np.sort(neg)
    tpr = 1.0 - np.searchsorted(ps, cand, side="left") / len(ps)   # share of positives >= t
    fpr = 1.0 - np.searchsorted(ns, cand, side="left") / len(ns)
    bal = (tpr + 1.0 - fpr) / 2.0
    i = int(np.argmax(bal))                                       # first maximum = lowest threshold
    return float(cand[i]), float(bal[i]), float(tpr[i]), float(fpr[i])


def floor_to(x: float, decimals: int) -> float:
    """``x`` rounded down to ``decimals`` decimals (a threshold never rises above the chosen score)."""
    f = 10.0 ** decimals
    return math.floor(x * f + 1e-9) / f


def quantiles(v) -> dict:
    v = np.asarray(v, np.float64)
    if len(v) == 0:
        return {"n": 0, "median": None, "p10": None, "p90": None}
    return {"n": int(len(v)), "median": float(np.median(v)), "p10": float(np.percentile(v, 10)),
            "p90": float(np.percentile(v, 90))}


def summarize(df: pd.DataFrame, score: str, decimals: int | None) -> dict:
    """Study figures of one score column over rows of ``df`` with a ``positive`` label."""
    d = df[np.isfinite(df[score].to_numpy(np.float64))]
    pos, neg = d.loc[d["positive"], score].to_numpy(), d.loc[~d["positive"], score].to_numpy()
    t, bal, tpr, fpr = best_threshold(pos, neg)
    if decimals is not None and np.isfinite(t):
        t = floor_to(t, decimals)
        tpr, fpr = rates(pos, neg, t)
        bal = (tpr + 1.0 - fpr) / 2.0
    return {"n_pos": int(len(pos)), "n_neg": int(len(neg)), "auc": roc_auc(pos, neg), "threshold": t,
            "balanced_accuracy": bal, "tpr": tpr, "fpr": fpr,
            "pos_median": float(np.median(pos)) if len(pos) else None,
            "neg_median": float(np.median(neg)) if len(neg) else None}


# -- scan-level statistics ------------------------------------------------------------------------------

def scan_matrix(rows: pd.DataFrame, score: str, on_target: str, turns: int) -> tuple[np.ndarray, np.ndarray]:
    """([S, F] scores in scan order, [S, F] bool "the frame's matched pixels lie on a target") of the scan
    rows (one per frame, columns ``scan``, ``frame`` 1..F); non-finite scores become -inf."""
    if len(rows) == 0:
        return np.zeros((0, turns)), np.zeros((0, turns), bool)
    r = rows.sort_values(["scan", "frame"])
    n = r["scan"].nunique()
    sc = r[score].to_numpy(np.float64).reshape(n, turns)
    sc = np.where(np.isfinite(sc), sc, -np.inf)
    return sc, r[on_target].to_numpy(bool).reshape(n, turns)


def scan_rates(s_pos: np.ndarray, t_pos: np.ndarray, s_neg: np.ndarray, thresholds, rule: str):
    """(TPR [T], FPR [T]) of scans under "accept when a frame scores >= t". A positive scan ([P, F] scores,
    [P, F] on-target flags, frames in scan order) counts when it is accepted *and* the frame the rule takes
    lies on a target (``first``: the first passing frame; ``best``: the best-scoring frame); a negative scan
    ([N, F]) counts as a false positive when any frame passes (both rules)."""
    t = np.asarray(thresholds, np.float64).reshape(-1)                      # [T]
    if len(s_neg):
        fpr = (s_neg.max(axis=1)[None, :] >= t[:, None]).mean(axis=1)
    else:
        fpr = np.full(len(t), np.nan)
    if len(s_pos) == 0:
        return np.full(len(t), np.nan), fpr
    if rule == "best":
        k = np.argmax(s_pos, axis=1)                                         # [P] the best frame
        hit = t_pos[np.arange(len(s_pos)), k]                                # [P]
        ok = (s_pos.max(axis=1)[None, :] >= t[:, None]) & hit[None, :]       # [T, P]
        return ok.mean(axis=1), fpr
    if rule != "first":
        raise ValueError(f"unknown scan rule {rule!r}")
    tpr = np.empty(len(t))
    for a in range(0, len(t), 256):                                          # [t, P, F] in chunks
        passing = s_pos[None, :, :] >= t[a:a + 256, None, None]
        k = np.argmax(passing, axis=2)                                       # first passing frame
        hit = np.take_along_axis(np.broadcast_to(t_pos, passing.shape), k[..., None], axis=2)[..., 0]
        tpr[a:a + 256] = (passing.any(axis=2) & hit).mean(axis=1)
    return tpr, fpr


def best_scan_threshold(s_pos, t_pos, s_neg, rule: str, decimals: int | None = THRESHOLD_DECIMALS):
    """(threshold, balanced accuracy, TPR, FPR) of :func:`scan_rates` maximising the scan-level balanced
    accuracy over the observed frame scores as thresholds (rounded down to ``decimals``; ties go to the
    lowest). NaNs when either side has no scan."""
    if len(s_pos) == 0 or len(s_neg) == 0:
        return float("nan"), float("nan"), float("nan"), float("nan")
    v = np.concatenate([s_pos.ravel(), s_neg.ravel()])
    cand = np.unique(v[np.isfinite(v)])
    if decimals is not None:
        cand = np.unique([floor_to(float(c), decimals) for c in cand])
    tpr, fpr = scan_rates(s_pos, t_pos, s_neg, cand, rule)
    bal = (tpr + 1.0 - fpr) / 2.0
    i = int(np.argmax(bal))
    return float(cand[i]), float(bal[i]), float(tpr[i]), float(fpr[i])


def validate_calibrate(c) -> None:
    """One-line UserError for ``nav.calibrate`` values the study cannot use."""
    checks = [
        (int(c.pos_frames) >= 1, f"nav.calibrate.pos_frames={c.pos_frames} must be >= 1"),
        (int(c.neg_instances) >= 0 and int(c.room_frames) >= 0, "nav.calibrate.neg_instances / room_frames must be >= 0"),
        (int(c.neg_instances) + int(c.room_frames) >= 1, "nav.calibrate needs at least one negative (neg_instances + room_frames >= 1)"),
        (0 < float(c.dist_min_m) <= float(c.dist_max_m), "nav.calibrate.dist_min_m must satisfy 0 < dist_min_m <= dist_max_m"),
        (0 < float(c.min_visible_frac) <= 1, f"nav.calibrate.min_visible_frac={c.min_visible_frac} must be in (0, 1]"),
        (0 <= float(c.max_target_frac) < float(c.min_visible_frac),
         "nav.calibrate.max_target_frac must satisfy 0 <= max_target_frac < min_visible_frac"),
        (int(c.tries) >= 1 and int(c.max_goals) >= 0, "nav.calibrate.tries must be >= 1 and max_goals >= 0"),
        (int(c.scan_pos) >= 1 and int(c.scan_neg) >= 1, "nav.calibrate.scan_pos / scan_neg must be >= 1"),
    ]
    for ok, msg in checks:
        if not ok:
            raise UserError(f"calibrate: {msg} (set it in conf/nav/default.yaml or on the command line)")


# -- frames -------------------------------------------------------------------------------------------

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


# -- one house ------------------------------------------------------------------------------------------

def calibrate_house(cfg, arts, progress: bool = True) -> tuple[pd.DataFrame, dict, pd.DataFrame]:
    """Per-frame scores of every goal of one house (rows: house-independent columns of the module doc),
    the house's ORB keypoint counts {frames: [..], pictures: [..]} and its scan table (one row per scan
    frame: ``scan``, ``frame`` 1..scan_turns, the scores and whether the frame's matched pixels lie on a
    target, ``sensor_on_target`` / ``orb_on_target``; :func:`goal_scans`)."""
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
                         "kind": "none", "viewed_instance": -1, "sensor": np.nan, "orb_inliers": np.nan})
            continue
        for obs, label, kind, iid in labelled:
            r = {"goal_id": gid, "modality": mod, "category": str(goal["category"]), "positive": label, "kind": kind,
                 "viewed_instance": iid, "cam_x": float(obs.c2w[0, 3]), "cam_z": float(obs.c2w[2, 3])}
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


# -- the study ------------------------------------------------------------------------------------------

def study(df: pd.DataFrame, current, scans: pd.DataFrame | None = None, turns: int = 12,
          current_rule: str = "first") -> dict:
    """Figures of the module doc over the per-frame table ``df`` (goals without a positive view dropped);
    ``current`` = the verify config the study started from (TPR / FPR at its thresholds are reported too).
    With the scan table ``scans`` (``turns`` frames a scan) the thresholds and the scan rule are chosen at
    the scan level (:func:`scan_study`; the per-frame choice stays in ``chosen_per_frame``): the image mode
    is still the per-frame AUC's."""
    d = df[df["kind"] != "none"]
    ot = d[d["modality"].isin(["object", "text"])]
    im = d[d["modality"] == "image"]
    groups = {
        "object/sensor": (d[d["modality"] == "object"], "sensor", THRESHOLD_DECIMALS, float(current.text_threshold)),
        "text/sensor": (d[d["modality"] == "text"], "sensor", THRESHOLD_DECIMALS, float(current.text_threshold)),
        "object+text/sensor": (ot, "sensor", THRESHOLD_DECIMALS, float(current.text_threshold)),
        "image/embedding": (im, "sensor", THRESHOLD_DECIMALS, float(current.image_threshold)),
        "image/orb": (im, "orb_inliers", None, float(current.orb_min_inliers)),
    }
    out = {}
    for name, (sub, col, dec, cur) in groups.items():
        s = summarize(sub, col, dec)
        v = sub[np.isfinite(sub[col].to_numpy(np.float64))]
        tpr, fpr = rates(v.loc[v["positive"], col], v.loc[~v["positive"], col], cur)
        s.update(current_threshold=cur, current_tpr=tpr, current_fpr=fpr)
        out[name] = s
    a_orb, a_emb = out["image/orb"]["auc"], out["image/embedding"]["auc"]
    mode = "embedding" if (np.isfinite(a_emb) and (not np.isfinite(a_orb) or a_emb > a_orb)) else "orb"
    chosen = {"text_threshold": out["object+text/sensor"]["threshold"], "image_mode": mode,
              "image_threshold": out["image/embedding"]["threshold"],
              "orb_min_inliers": int(out["image/orb"]["threshold"]) if np.isfinite(out["image/orb"]["threshold"]) else None}
    res = {"scores": out, "chosen": chosen}
    if scans is not None and len(scans):
        res["scans"], res["chosen"] = scan_study(scans, current, mode, int(turns), str(current_rule))
        res["chosen_per_frame"] = chosen
    return res


SCAN_GROUPS = {"object/sensor": (("object",), "sensor"), "text/sensor": (("text",), "sensor"),
               "object+text/sensor": (("object", "text"), "sensor"), "image/embedding": (("image",), "sensor"),
               "image/orb": (("image",), "orb_inliers")}


def scan_study(scans: pd.DataFrame, current, image_mode: str, turns: int, current_rule: str) -> tuple[dict, dict]:
    """Scan-level figures ({group: {rule: ...}}) and the choice made on them: per rule and group the
    threshold maximising scan balanced accuracy (:func:`best_scan_threshold`), with TPR / FPR at the
    configured thresholds and rule beside it; the rule is the one with the higher mean balanced accuracy
    over object + text and the image goals' mode (a tie keeps ``first``)."""
    cur_t = {"sensor": None, "orb_inliers": float(current.orb_min_inliers)}
    out = {}
    for name, (mods, col) in SCAN_GROUPS.items():
        sub = scans[scans["modality"].isin(mods)]
        onc = "sensor_on_target" if col == "sensor" else "orb_on_target"
        s_pos, t_pos = scan_matrix(sub[sub["positive"]], col, onc, turns)
        s_neg, _ = scan_matrix(sub[~sub["positive"]], col, onc, turns)
        cur = cur_t[col] if col == "orb_inliers" else float(current.image_threshold if mods == ("image",) else current.text_threshold)
        dec = None if col == "orb_inliers" else THRESHOLD_DECIMALS
        per = {"n_pos": int(len(s_pos)), "n_neg": int(len(s_neg)),
               "pos_on_target_best": float(t_pos[np.arange(len(s_pos)), np.argmax(s_pos, axis=1)].mean()) if len(s_pos) else None,
               "auc_max": roc_auc(s_pos.max(axis=1) if len(s_pos) else [], s_neg.max(axis=1) if len(s_neg) else [])}
        for rule in SCAN_RULES:
            t, bal, tpr, fpr = best_scan_threshold(s_pos, t_pos, s_neg, rule, dec)
            ctpr, cfpr = scan_rates(s_pos, t_pos, s_neg, [cur], rule) if len(s_pos) and len(s_neg) else ([np.nan], [np.nan])
            per[rule] = {"threshold": t, "balanced_accuracy": bal, "tpr": tpr, "fpr": fpr, "current_threshold": cur,
                         "current_tpr": float(ctpr[0]), "current_fpr": float(cfpr[0])}
        out[name] = per
    img = "image/embedding" if image_mode == "embedding" else "image/orb"

    def score(rule):
        v = [out[g][rule]["balanced_accuracy"] for g in ("object+text/sensor", img)]
        return float(np.mean(v)) if all(np.isfinite(v)) else -np.inf

    rule = "best" if score("best") > score("first") else "first"
    ot, im = out["object+text/sensor"][rule], out[img][rule]
    chosen = {"scan_decision": rule, "text_threshold": ot["threshold"], "image_mode": image_mode,
              "image_threshold": im["threshold"] if image_mode == "embedding" else float(current.image_threshold),
              "orb_min_inliers": int(im["threshold"]) if image_mode == "orb" and np.isfinite(im["threshold"])
              else int(current.orb_min_inliers)}
    out["current_rule"] = current_rule
    return out, chosen


def house_counts(df: pd.DataFrame) -> dict:
    """{modality: {goals, goals_without_view, pos, neg_other, neg_room}} of one house's table."""
    out = {}
    for m in ("object", "text", "image"):
        d = df[df["modality"] == m]
        none = d[d["kind"] == "none"]
        out[m] = {"goals": int(d["goal_id"].nunique()), "goals_without_view": int(none["goal_id"].nunique()),
                  "pos": int((d["kind"] == "target").sum()), "neg_other": int((d["kind"] == "other").sum()),
                  "neg_room": int((d["kind"] == "room").sum())}
    return out


def _fmt(x, nd=3) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    return f"{x:.{nd}f}" if isinstance(x, float) else str(x)


def summary_markdown(res: dict) -> str:
    s, ch = res["study"]["scores"], res["study"]["chosen"]
    kp = res["orb_keypoints"]
    c = res["calibrate"]
    lines = ["## Verifier calibration on dev houses (`make calibrate-verify`)", "",
             f"Scene {res['scene']}, dev houses {res['houses']}, frames {res['resolution']} (the exploration's "
             f"sensor). Per goal: up to {c['pos_frames']} views of a target from navigable cells "
             f"{c['dist_min_m']}-{c['dist_max_m']} m from its centre, facing it (positives); one such view of each "
             f"of the {c['neg_instances']} nearest other-category instances and {c['room_frames']} frame(s) of the "
             "target's room without a target pixel (negatives). Scores: `Verifier.check` of `pipeline/nav/verify.py` "
             "with localize's goal embedding. Ground truth only places the camera and labels frames. "
             f"Run on {res['machine']}; {res['seconds']} s.", "",
             "| modality / score | pos | neg | AUC | threshold | bal. acc. | TPR | FPR | median pos / neg | "
             "TPR / FPR at the thresholds configured when run |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, r in s.items():
        nd = 0 if name.endswith("orb") else 3
        lines.append(f"| {name} | {r['n_pos']} | {r['n_neg']} | {_fmt(r['auc'])} | {_fmt(r['threshold'], nd if nd else 0)} | "
                     f"{_fmt(r['balanced_accuracy'])} | {_fmt(r['tpr'])} | {_fmt(r['fpr'])} | "
                     f"{_fmt(r['pos_median'], nd or 1)} / {_fmt(r['neg_median'], nd or 1)} | "
                     f"{_fmt(r['current_tpr'], 2)} / {_fmt(r['current_fpr'], 2)} (at {_fmt(r['current_threshold'], 0 if nd == 0 else 2)}) |")
    sc = res["study"].get("scans")
    if sc:
        lines += ["", "### Scan level (the decision the agent makes)", "",
                  f"Per goal: up to {c['scan_pos']} scans from target views (positives) and {c['scan_neg']} from views of "
                  f"the nearest other-category instances farther than {res['indexing_m']} m (nav.indexing_m) from every "
                  f"target, whose frames show no target (negatives); a scan is {res['scan_turns']} left turns from the "
                  "heading that faces the viewed instance, so the frame facing it comes last, as when the agent arrives "
                  "at a candidate. A positive scan counts when it is accepted and the frame the rule takes has its "
                  "matched pixels on a target (half of them or more); a negative one counts as a false positive when "
                  "any frame passes. Rules: `first` = the first passing frame (the scan stops there), `best` = the "
                  "best-scoring frame of the whole scan. Threshold: the one maximising scan balanced accuracy.", "",
                  "| group | rule | pos / neg scans | AUC (scan max) | threshold | bal. acc. | TPR | FPR | "
                  "TPR / FPR at the thresholds configured when run |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
        for name in SCAN_GROUPS:
            g = sc[name]
            for rule in SCAN_RULES:
                r = g[rule]
                nd = 0 if name.endswith("orb") else 4
                lines.append(f"| {name} | {rule} | {g['n_pos']} / {g['n_neg']} | {_fmt(g['auc_max'])} | "
                             f"{_fmt(r['threshold'], nd)} | {_fmt(r['balanced_accuracy'])} | {_fmt(r['tpr'])} | "
                             f"{_fmt(r['fpr'])} | {_fmt(r['current_tpr'], 2)} / {_fmt(r['current_fpr'], 2)} "
                             f"(at {_fmt(r['current_threshold'], nd)}) |")
        lines += ["", f"Scan-level optimum: scan_decision = **{ch['scan_decision']}** (higher mean scan balanced "
                  f"accuracy over object + text and image/{ch['image_mode']}), text_threshold = {ch['text_threshold']}, "
                  f"image_mode = **{ch['image_mode']}** (per-frame AUC), image_threshold = {ch['image_threshold']}, "
                  f"orb_min_inliers = {ch['orb_min_inliers']}. The thresholds the agent uses are chosen by the "
                  "dev-house navigation study `make tune-nav` (conf/tune/nav/verify.yaml), which compares settings "
                  "taken from this table."]
    fr = res["study"].get("chosen_per_frame") or ch
    lines += ["", f"{'Per-frame optimum' if sc else 'Chosen (conf/nav/default.yaml `verify:`)'}: "
              f"text_threshold = {fr['text_threshold']} (object + text pooled: the verifier has one threshold for both), "
              f"image_mode = **{ch['image_mode']}** (higher AUC), image_threshold = {fr['image_threshold']}, "
              f"orb_min_inliers = {fr['orb_min_inliers']}.", "",
              f"ORB keypoints at {res['resolution']} (upscaled {res['orb_upscale']}x): frames median "
              f"{_fmt(kp['frames']['median'], 0)} (10-90 %: {_fmt(kp['frames']['p10'], 0)}-{_fmt(kp['frames']['p90'], 0)}, "
              f"n = {kp['frames']['n']}; ORB stops at nav.verify.orb_features = {res['orb_features']}), goal pictures median {_fmt(kp['pictures']['median'], 0)} "
              f"({_fmt(kp['pictures']['p10'], 0)}-{_fmt(kp['pictures']['p90'], 0)}, n = {kp['pictures']['n']}).", "",
              "The same verifier (and so this one calibration) serves every navigation method (lagmemo, vlmaps, "
              "frontier, oracle_candidates): the same budget for all.", "",
              "| house | modality | goals | without a view | pos | neg (other) | neg (room) |",
              "|---|---|---:|---:|---:|---:|---:|"]
    for h, per in res["per_house"].items():
        for m, v in per.items():
            lines.append(f"| {h} | {m} | {v['goals']} | {v['goals_without_view']} | {v['pos']} | {v['neg_other']} | "
                         f"{v['neg_room']} |")
    return "\n".join(lines) + "\n"


def _plain(x):
    """JSON-safe copy of ``x``: NaN / inf -> None, numpy scalars -> Python."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    return x


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def dev_study_args(argv: list[str], cli_opts: tuple, where: str) -> tuple[dict, list, str, list[int]]:
    """(the study's own ``key=value`` options, the config overrides, the scene, the dev house seeds) of a
    dev-house study's command line: ``houses=`` (default: the study houses of ``conf/tune/lagmemo.yaml``
    for its scene, else the scene's own seed), refused unless every house is a dev seed."""
    from pipeline import runner
    from pipeline.eval.tune import load_study
    from pipeline.world.splits import check_split

    opts = {a.split("=", 1)[0]: a.split("=", 1)[1] for a in argv if a.split("=", 1)[0] in cli_opts}
    extra = [a for a in argv if a.split("=", 1)[0] not in cli_opts]
    st = load_study("lagmemo")
    scene = opts.get("scene", str(st["scene"]))
    try:
        if "houses" in opts:
            houses = [int(h) for h in opts["houses"].split(",") if h.strip()]
        elif scene == str(st["scene"]):
            houses = [int(h) for h in st["houses"]]
        else:
            houses = [int(runner.compose([f"scene={scene}", *extra]).scene.seed)]
    except ValueError as e:
        raise UserError(f"{where}: houses={opts.get('houses')!r} is not a comma-separated list of seeds") from e
    try:
        check_split(houses, "dev")
    except ValueError as e:
        raise UserError(f"{where}: {e}; studies run on dev houses only (houses=...)") from e
    return opts, extra, scene, houses


def main(argv: list[str]) -> int:
    from omegaconf import OmegaConf

    from pipeline import runner
    from pipeline.config import resolve_path
    from pipeline.eval.results import machine
    from pipeline.nav.config import validate_nav

    try:
        opts, extra, scene, houses = dev_study_args(argv, CLI_OPTS, "calibrate")
        out = resolve_path(opts.get("out", DEFAULT_OUT))
        out.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        frames, scans, kp_f, kp_p, per_house, cfg = [], [], [], [], {}, None
        for h in houses:
            cfg = runner.compose([f"scene={scene}", f"scene.seed={h}", *extra, "runtime.progress=false"])
            validate_nav(cfg.nav)
            validate_calibrate(cfg.nav.calibrate)
            runner.configure_threads(cfg)
            arts = runner.run_target(cfg, "goals", report=lambda s: None)
            df, kp, sc = calibrate_house(cfg, arts)
            df.insert(0, "house", int(h))
            frames.append(df)
            if len(sc):
                sc.insert(0, "house", int(h))
                sc["scan"] += sum(int(x["scan"].nunique()) for x in scans)     # unique over houses
                scans.append(sc)
            kp_f += kp["frames"]
            kp_p += kp["pictures"]
            per_house[str(h)] = house_counts(df)
        df = pd.concat(frames, ignore_index=True)
        scans = pd.concat(scans, ignore_index=True) if scans else pd.DataFrame()
        if not (df["kind"] != "none").any():
            raise UserError("calibrate: no goal got a positive view; lower nav.calibrate.min_visible_frac or widen "
                            "dist_min_m / dist_max_m")
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    res = {"scene": scene, "houses": houses, "overrides": extra,
           "resolution": f"{int(cfg.scene.camera.width * cfg.scene.camera.resolution_scale)}x"
                         f"{int(cfg.scene.camera.height * cfg.scene.camera.resolution_scale)}",
           "orb_upscale": float(cfg.nav.verify.orb_upscale), "orb_features": int(cfg.nav.verify.orb_features),
           "calibrate": OmegaConf.to_container(cfg.nav.calibrate, resolve=True),
           "verify_start": OmegaConf.to_container(cfg.nav.verify, resolve=True),
           "scan_turns": int(cfg.nav.scan_turns), "indexing_m": float(cfg.nav.indexing_m),
           "study": study(df, cfg.nav.verify, scans, int(cfg.nav.scan_turns), str(cfg.nav.scan_decision)),
           "orb_keypoints": {"frames": quantiles(kp_f), "pictures": quantiles(kp_p)},
           "per_house": per_house, "machine": machine(), "seconds": round(time.perf_counter() - t0, 1)}
    md = summary_markdown(res)
    tmp = out / "verify_calibration.parquet.tmp"
    df.to_parquet(tmp, index=False)
    os.replace(tmp, out / "verify_calibration.parquet")
    if len(scans):
        tmp = out / "verify_calibration_scans.parquet.tmp"
        scans.to_parquet(tmp, index=False)
        os.replace(tmp, out / "verify_calibration_scans.parquet")
    _write(out / "verify_calibration.json", json.dumps(_plain(res), indent=1, allow_nan=False))
    _write(out / "verify_calibration.md", md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
