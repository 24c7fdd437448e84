"""Dev-house study of the on-site verifier on both memories' real candidate lists (``make study-verify``).

``python -m pipeline.nav.onsite_study [houses=2,3,4] [scene=eval_house] [out=DIR | publish=true] [overrides ...]``

For each dev house the pipeline runs (or is reused) up to ``localize``; for every scorable goal and both
memory methods (LagMemo, VLMaps) the navigation agent's candidate list
(``candidates.parquet`` of localize, :func:`pipeline.nav.run.candidate_table`, ``nav.top_k``) is visited candidate by candidate exactly as
the agent visits it (:meth:`pipeline.nav.policy.Navigator.visit`: the approach drive with its views of the
candidate, facing it, repositioning when it is hidden, the look turns) on the map the exploration built,
from a start cell ``study.start_m`` from the candidate. The verifier records the masks of every frame that
looks at the candidate. The same arrival pose also gets the frame rule's 12-turn scan (its scan score: the
best mask over the scan, :meth:`pipeline.nav.verify.Verifier.check`), so both verifiers are compared on the
same visits.

Ground truth labels a candidate *right* when it lies within ``nav.indexing_m`` of a target's footprint
(ground plane) and places the start cell; it feeds nothing to the verifier.

**Selection rule (fixed before the run).** From the recorded frames, offline:

1. the settings of :data:`STEPS`, one at a time in that order, each value scored by the mean over the three
   modalities of the ROC AUC of the on-site score (right vs wrong visited candidates, both methods pooled);
   the best value is kept, ties keep the current value (the config's);
2. then, with those settings, per modality the ``accept`` threshold (candidates: the 5 %, 10 %, ..., 95 %
   quantiles of that modality's combined scores) and, shared by all modalities, ``memory_weight`` from
   :data:`MEMORY_WEIGHTS` and ``floor_margin`` from :data:`FLOOR_MARGINS`, maximising the decision value:
   the mean over both methods of (share of lists whose accepted candidate is right + :data:`NONE_VALUE` x
   share of lists where none is accepted, the frontier fallback's dev-house success rate). The decision per
   list is the policy's: the first candidate whose combined score passes, else the best visited one within
   ``floor_margin`` of the threshold, else none. Ties keep the smaller threshold, weight and margin.

Writes ``onsite_study.{json,md}`` and the per-visit table ``onsite_study.parquet`` under ``out``
(default: the artifact root's ``studies/`` folder; ``publish=true`` writes into ``benchmarks/results/``,
:mod:`pipeline.studies`).
"""

from __future__ import annotations

import itertools
import sys
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from tqdm import tqdm

from pipeline.errors import UserError
from pipeline.studies import OUT_USAGE, answer_help

CLI_OPTS = ("houses", "out", "publish", "scene", "start_m", "max_goals", "legacy", "seed")
USAGE = f"""usage: python -m pipeline.nav.onsite_study [options] [hydra overrides ...]   (make study-verify ARGS='...')

Dev-house study of the on-site (object-hypothesis) verifier: both memories' candidate lists visited as the
agent visits them, every frame recorded; offline selection of the verifier settings and thresholds;
writes onsite_study.{{json,md,parquet}}.

options:
  houses=2,3,4     dev house seeds (default: the study houses of conf/tune/lagmemo.yaml)
  scene=NAME       the scene config (default: eval_house)
  start_m=2.5      start distance from each candidate (m)
  max_goals=0      goals per house (0 = all)
  legacy=true      also score the frame rule's 12-turn scan
  seed=0           start-cell seed
{OUT_USAGE}
"""
#: offline settings in the order the rule tries them: (config key, values)
#: (``distractor_weight`` is the object / text weight, ``image_distractor_weight`` the image goals' one)
STEPS = (("gate_m", (0.5, 0.8, 1.2)), ("pick", ("best", "nearest")), ("fusion", ("mean", "score_mean")),
         ("distractor_weight", (0.0, 0.5, 1.0)), ("image_distractor_weight", (0.0, 0.5, 1.0)),
         ("same_label_cos", (0.7, 0.8, 0.9)), ("view_m", (0.0, 1.5, 2.5)), ("look_turns", (0, 1)),
         ("image_query", ("whole", "central", "mean")))
MEMORY_WEIGHTS = (0.0, 0.5, 1.0, 2.0, 4.0)
FLOOR_MARGINS = (0.0, 0.05, 0.1, 0.2)
NONE_VALUE = 0.1
MODALITIES = ("object", "text", "image")
METHODS = ("lagmemo", "vlmaps")


@dataclass
class Visit:
    """One candidate visit: labels (scorer side) and the frames that looked at the candidate."""

    house: int
    goal_id: str
    modality: str
    method: str
    rank: int
    xyz: np.ndarray                # [3] world
    memory_rel: float              # retrieval score minus the list's best
    right: bool
    reached: bool = False
    frames: list = field(default_factory=list)   # [(features [M, D], centres [M, 3], ok [M], source, dist_m)]
    legacy: float = float("nan")                 # frame rule: best mask cosine over a 12-turn scan
    steps: int = 0


def _recording_verifier(*args):
    """The navigation verifier, also keeping every frame it scores for a hypothesis (``hyp.records``:
    features, centres, eligibility, source, camera distance to the candidate); the study only."""
    from pipeline.nav.verify import ObjectVerifier

    class Recording(ObjectVerifier):
        def observe(self, hyp, fm, goal, source=""):
            d = float(np.hypot(fm.camera[0] - hyp.xyz[0], fm.camera[2] - hyp.xyz[2]))
            hyp.__dict__.setdefault("records", []).append((fm.features, fm.centres, fm.ok, source, d))
            return super().observe(hyp, fm, goal, source)

    return Recording(*args)


# -- offline scores ------------------------------------------------------------------------------------

def goal_vectors(q: np.ndarray, names: np.ndarray, same_label_cos: float) -> tuple[np.ndarray, np.ndarray]:
    """(query [D] normalised, distractors [K, D]: names below ``same_label_cos`` with the query)."""
    q = q / max(float(np.linalg.norm(q)), 1e-12)
    return q, names[(names @ q) < same_label_cos] if len(names) else names


def visit_score(v: Visit, q: np.ndarray, dist: np.ndarray, s: dict) -> float:
    """The on-site score of one visit under settings ``s`` (the :class:`~pipeline.nav.verify.ObjectVerifier`
    rule, recomputed from the recorded frames); -inf when no frame keeps a gated mask."""
    w = float(s["image_distractor_weight"] if v.modality == "image" else s["distractor_weight"])
    feats, scores = [], []
    for F, C, ok, src, d in v.frames:
        if src == "approach" and d > float(s["view_m"]):
            continue
        if src == "look" and int(s["look_turns"]) == 0:
            continue
        gd = np.hypot(C[:, 0] - v.xyz[0], C[:, 2] - v.xyz[2])
        idx = np.nonzero(ok & (gd <= float(s["gate_m"])))[0]
        if len(idx) == 0:
            continue
        f = F[idx].astype(np.float32)
        sc = f @ q
        if w != 0 and len(dist):
            sc = sc - w * (f @ dist.T).max(axis=1)
        j = int(np.argmin(gd[idx])) if s["pick"] == "nearest" else int(np.argmax(sc))
        feats.append(f[j])
        scores.append(float(sc[j]))
    if not feats:
        return float("-inf")
    if s["fusion"] == "score_mean":
        return float(np.mean(scores))
    m = np.mean([x / max(float(np.linalg.norm(x)), 1e-12) for x in feats], axis=0)
    m = m / max(float(np.linalg.norm(m)), 1e-12)
    out = float(m @ q)
    if w != 0 and len(dist):
        out -= w * float((dist @ m).max())
    return out


def all_scores(visits: list, queries: dict, names: np.ndarray, s: dict) -> np.ndarray:
    """[V] on-site scores of every visit under settings ``s``."""
    cache: dict = {}
    out = np.full(len(visits), -np.inf)
    for i, v in enumerate(visits):
        if not v.reached:
            continue
        key = (v.goal_id, v.house)
        if key not in cache:
            whole, central = queries[key]
            mode = s["image_query"] if v.modality == "image" else "whole"
            q = whole if mode == "whole" or central is None else (
                central if mode == "central" else whole / np.linalg.norm(whole) + central)
            cache[key] = goal_vectors(np.asarray(q, np.float32), names, float(s["same_label_cos"]))
        q, d = cache[key]
        out[i] = visit_score(v, q, d, s)
    return out


def auc_by_modality(visits: list, scores: np.ndarray) -> dict:
    """{modality: AUC of right vs wrong reached candidates} (-inf scores included as the lowest)."""
    from pipeline.nav.calibrate.stats import roc_auc

    right = np.array([v.right for v in visits])
    reached = np.array([v.reached for v in visits])
    mods = np.array([v.modality for v in visits])
    sc = np.where(np.isfinite(scores), scores, -10.0)
    return {m: roc_auc(sc[reached & right & (mods == m)], sc[reached & ~right & (mods == m)]) for m in MODALITIES}


def decide_lists(visits: list, combined: np.ndarray, thr: dict, floor: float) -> pd.DataFrame:
    """Per (house, goal, method) list: the policy's decision (module doc) -> accepted rank and whether it
    is right; rows {house, goal_id, modality, method, accepted, right}."""
    rows = []
    key = lambda i: (visits[i].house, visits[i].goal_id, visits[i].method)
    order = sorted(range(len(visits)), key=lambda i: (key(i), visits[i].rank))
    for k, grp in itertools.groupby(order, key=key):
        grp = [i for i in grp if visits[i].reached and np.isfinite(combined[i])]
        if not grp:
            v0 = visits[next(iter(i for i in order if key(i) == k))]
            rows.append((*k, v0.modality, -1, False))
            continue
        t = thr[visits[grp[0]].modality]
        acc = next((i for i in grp if combined[i] >= t), None)
        if acc is None:
            best = max(grp, key=lambda i: (combined[i], -visits[i].rank))
            acc = best if combined[best] >= t - floor else None
        v = visits[grp[0]]
        rows.append((v.house, v.goal_id, v.method, v.modality, -1 if acc is None else visits[acc].rank,
                     False if acc is None else bool(visits[acc].right)))
    return pd.DataFrame(rows, columns=["house", "goal_id", "method", "modality", "accepted", "right"])


def decision_value(lists: pd.DataFrame) -> float:
    """Mean over methods of (share right + NONE_VALUE x share none accepted)."""
    vals = []
    for _, g in lists.groupby("method"):
        vals.append(float(g["right"].mean()) + NONE_VALUE * float((g["accepted"] < 0).mean()))
    return float(np.mean(vals)) if vals else float("nan")


def select(visits: list, queries: dict, names: np.ndarray, start: dict) -> dict:
    """The module's selection rule: settings by mean AUC, then thresholds, memory weight and floor."""
    s = dict(start)
    ladder = []
    for key, values in STEPS:
        means = {}
        for val in dict.fromkeys((s[key], *values)):
            auc = auc_by_modality(visits, all_scores(visits, queries, names, {**s, key: val}))
            means[val] = float(np.nanmean(list(auc.values())))
            ladder.append({"step": key, "value": val, "auc": auc, "mean_auc": means[val]})
        top = max(means.values())
        s[key] = s[key] if means[s[key]] >= top - 1e-12 else next(v for v in values if means[v] >= top - 1e-12)
    onsite = all_scores(visits, queries, names, s)
    mem = np.array([v.memory_rel for v in visits])
    mods = np.array([v.modality for v in visits])
    best = None
    for w in MEMORY_WEIGHTS:
        comb = onsite + w * mem
        grids = {}
        for m in MODALITIES:
            c = comb[(mods == m) & np.isfinite(comb)]
            grids[m] = sorted(set(np.round(np.quantile(c, np.arange(0.05, 0.96, 0.05)), 4))) if len(c) else [0.0]
        for fl in FLOOR_MARGINS:
            thr = {m: grids[m][len(grids[m]) // 2] for m in MODALITIES}
            for _ in range(2):                   # per modality, the others held (coordinate ascent, two passes)
                for m in MODALITIES:
                    vals = []
                    for t in grids[m]:
                        lists = decide_lists(visits, comb, {**thr, m: t}, fl)
                        vals.append((decision_value(lists[lists["modality"] == m]), -t, t))
                    thr[m] = max(vals)[2]
            lists = decide_lists(visits, comb, thr, fl)
            val = decision_value(lists)
            cand = (val, -w, -fl)
            if best is None or cand > best[0]:
                best = (cand, w, fl, dict(thr), lists)
    (_, w, fl, thr, lists) = best
    s.update(memory_weight=w, floor_margin=fl, accept=thr)
    return {"settings": s, "ladder": ladder, "lists": lists, "onsite": onsite}


# -- one house -------------------------------------------------------------------------------------------

def study_house(cfg, arts, start_m: float, legacy: bool, max_goals: int, seed: int, progress: bool = True):
    """Visits of every candidate of every goal of one house -> ([Visit], {(goal, house): (whole, central)}, names)."""
    from pipeline.nav.planner import yaw_towards
    from pipeline.nav.planner import StuckMonitor
    from pipeline.nav.policy import Navigator, SubtaskOutcome, _Budget
    from pipeline.nav.run import agent_inputs, build_sim, candidate_table
    from pipeline.nav.score import footprint_distance
    from pipeline.nav.sim import AgentView
    from pipeline.nav.verify import GoalQuery
    from pipeline.perception import build_encoder, build_segmenter

    nav, house = cfg.nav, int(cfg.scene.seed)
    explore, goals_art, loc = arts["explore"], arts["goals"], arts["localize"]
    goals = goals_art.table("goals")
    goals = goals[goals["scorable"].astype(bool)] if "scorable" in goals else goals
    if max_goals > 0:
        goals = goals.head(max_goals)
    gimg, embeddings, pred, methods_run, base, _ = agent_inputs(explore, goals_art, loc, cfg.explore, nav.map)
    sim = build_sim(cfg.scene, cfg.explore)
    ver = _recording_verifier(build_segmenter(cfg.perception, intrinsics=sim.intrinsics),
                              build_encoder(cfg.perception), nav.verify, sim.intrinsics)
    boxes = {int(i.instance_id): (np.asarray(i.box_min, float), np.asarray(i.box_max, float)) for i in sim.house.instances}
    cands = {meth: candidate_table(pred, meth, methods_run, int(nav.top_k)) for meth in METHODS}
    rng = np.random.default_rng([int(seed), house])
    rr, cc = np.nonzero(sim.navigable)
    cx_all, cz_all = sim.grid.to_world(rr, cc)
    visits, queries = [], {}
    agent = AgentView(sim)
    for _, g in tqdm(goals.iterrows(), total=len(goals), desc=f"onsite study house {house}", disable=not progress):
        gid, mod = str(g["goal_id"]), str(g["modality"])
        if gid not in embeddings:
            continue
        img = np.asarray(gimg[int(g["image_index"])]) if mod == "image" and gimg is not None else None
        q = GoalQuery(gid, mod, np.asarray(embeddings[gid], np.float32), img)
        queries[(gid, house)] = (q.embedding, ver.central_embedding(img) if img is not None else None)
        targets = [boxes[int(i)] for i in np.asarray(g["instance_ids"]).reshape(-1) if int(i) in boxes]
        for meth in METHODS:
            lst = np.asarray(cands[meth].get(gid, np.zeros((0, 4))), np.float64).reshape(-1, 4)
            best = float(lst[:, 3].max()) if len(lst) else 0.0
            for k, row in enumerate(lst):
                xyz = row[:3]
                right = any(float(footprint_distance(np.float64(xyz[0]), np.float64(xyz[2]), lo, hi)) <= float(nav.indexing_m)
                            for lo, hi in targets)
                v = Visit(house, gid, mod, meth, k + 1, xyz, float(row[3]) - best, bool(right))
                visits.append(v)
                d = np.hypot(cx_all - xyz[0], cz_all - xyz[2])
                pick = np.nonzero(np.abs(d - start_m) <= 0.25)[0]
                if len(pick) == 0:
                    continue
                i = int(rng.choice(pick))
                x0, z0 = float(cx_all[i]), float(cz_all[i])
                agent.reset(x0, z0, yaw_towards(x0, z0, xyz[0], xyz[2]) + float(rng.uniform(-45, 45)))
                navi = Navigator(agent, base.copy(), nav, ver, float(cfg.explore.turn_deg), int(cfg.explore.min_frontier_cells))
                navi.out, navi.queue, navi.stuck = SubtaskOutcome(), [], StuckMonitor(nav.planner, float(cfg.explore.turn_deg))
                navi.observe_and_map()
                try:
                    hyp = navi.visit(q, k + 1, xyz, v.memory_rel)
                except _Budget:              # the step limit: counted as not reached
                    hyp = None
                v.steps = navi.out.steps
                if hyp is None:
                    continue
                v.reached, v.frames = True, hyp.__dict__.get("records", [])
                if legacy:
                    x, z, yaw = agent.pose()
                    yaw0 = yaw_towards(x, z, xyz[0], xyz[2])
                    best_s = -1.0
                    for t in range(1, int(nav.scan_turns) + 1):
                        agent.reset(x, z, yaw0 + float(cfg.explore.turn_deg) * t)
                        o = agent.observe()
                        best_s = max(best_s, ver.check(o.rgb, o.depth, q).score)
                    v.legacy = best_s
    names = np.asarray(ver.name_emb, np.float32)
    return visits, queries, names


def visits_table(visits: list, onsite: np.ndarray, combined: np.ndarray) -> pd.DataFrame:
    return pd.DataFrame([{"house": v.house, "goal_id": v.goal_id, "modality": v.modality, "method": v.method,
                          "rank": v.rank, "x": float(v.xyz[0]), "y": float(v.xyz[1]), "z": float(v.xyz[2]),
                          "memory_rel": v.memory_rel, "right": v.right, "reached": v.reached, "views": len(v.frames),
                          "steps": v.steps, "legacy_scan": v.legacy, "onsite": float(onsite[i]),
                          "combined": float(combined[i])} for i, v in enumerate(visits)])


def summarize(visits: list, queries: dict, names: np.ndarray, start: dict) -> dict:
    """Selection (module rule) plus the comparison with the frame rule and with the start settings."""
    sel = select(visits, queries, names, start)
    s = sel["settings"]
    onsite = sel["onsite"]
    mem = np.array([v.memory_rel for v in visits])
    combined = onsite + float(s["memory_weight"]) * mem
    legacy = np.array([v.legacy for v in visits])
    start_scores = all_scores(visits, queries, names, start)
    lists = sel["lists"]
    per_method = {}
    for meth, g in lists.groupby("method"):
        top1 = [bool(next((v.right for v in visits if v.house == r.house and v.goal_id == r.goal_id
                           and v.method == meth and v.rank == 1), False)) for r in g.itertuples()]
        per_method[meth] = {"lists": int(len(g)), "accepted_right": float(g["right"].mean()),
                            "none": float((g["accepted"] < 0).mean()), "top1_right": float(np.mean(top1)) if top1 else None,
                            "by_modality": {m: float(x["right"].mean()) for m, x in g.groupby("modality")}}
    reached = np.array([v.reached for v in visits])
    return {
        "settings": s,
        "auc": {"hypothesis_selected": auc_by_modality(visits, onsite),
                "hypothesis_combined": auc_by_modality(visits, combined),
                "hypothesis_start": auc_by_modality(visits, start_scores),
                "frame_rule_scan": auc_by_modality(visits, np.where(np.isfinite(legacy), legacy, -10.0))},
        "ladder": sel["ladder"], "decision": per_method,
        "visits": {"n": len(visits), "reached": int(reached.sum()),
                   "right": int(sum(v.right for v in visits)),
                   "mean_views": float(np.mean([len(v.frames) for v in visits if v.reached])) if reached.any() else None,
                   "with_view": float(np.mean([len(v.frames) > 0 for v in visits if v.reached])) if reached.any() else None},
        "_table": visits_table(visits, onsite, combined),
    }


def summary_markdown(res: dict) -> str:
    s, a = res["settings"], res["auc"]
    f = lambda x: "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.3f}"
    lines = ["## On-site verifier study on dev houses (`make study-verify`)", "",
             f"Houses {res['houses']} ({res['scene']}), {res['visits']['n']} candidate visits "
             f"({res['visits']['reached']} reached, {res['visits']['right']} right candidates), "
             f"mean {f(res['visits']['mean_views'])} views per reached visit. {res['seconds']} s; {res['machine']}.", "",
             "| scan-level AUC (right vs wrong candidate) | object | text | image |", "|---|---:|---:|---:|"]
    for k, name in (("frame_rule_scan", "frame rule (best mask of a 12-turn scan)"),
                    ("hypothesis_start", "hypothesis, config settings"),
                    ("hypothesis_selected", "hypothesis, selected settings"),
                    ("hypothesis_combined", "hypothesis + memory term (selected)")):
        lines.append(f"| {name} | " + " | ".join(f(a[k][m]) for m in MODALITIES) + " |")
    lines += ["", "Selected: " + ", ".join(f"{k} = {s[k]}" for k, _ in STEPS) +
              f", memory_weight = {s['memory_weight']}, floor_margin = {s['floor_margin']}, accept = "
              + ", ".join(f"{m} {s['accept'][m]}" for m in MODALITIES), "",
              "| method | lists | accepted right | none accepted | rank-1 right |", "|---|---:|---:|---:|---:|"]
    for meth, d in res["decision"].items():
        lines.append(f"| {meth} | {d['lists']} | {f(d['accepted_right'])} | {f(d['none'])} | {f(d['top1_right'])} |")
    lines += ["", "Ladder (mean AUC over modalities per value, one setting at a time):", "",
              "| setting | value | object | text | image | mean |", "|---|---|---:|---:|---:|---:|"]
    for r in res["ladder"]:
        lines.append(f"| {r['step']} | {r['value']} | " + " | ".join(f(r["auc"][m]) for m in MODALITIES)
                     + f" | {f(r['mean_auc'])} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    if answer_help(argv, USAGE):
        return 0

    from omegaconf import OmegaConf

    from pipeline import runner
    from pipeline.eval.results import machine
    from pipeline.nav.config import validate_nav
    from pipeline.studies import dev_study_args, study_out, write_json, write_text

    try:
        opts, extra, scene, houses = dev_study_args(argv, CLI_OPTS, "study-verify")
        try:
            start_m, max_goals = float(opts.get("start_m", 2.5)), int(opts.get("max_goals", 0))
            seed = int(opts.get("seed", 0))
        except ValueError as e:
            raise UserError(f"study-verify: bad option ({e}); start_m=2.5 max_goals=0 seed=0") from None
        legacy = opts.get("legacy", "true").lower() in ("1", "true", "yes")
        dest = study_out(opts, runner.compose([f"scene={scene}", *extra]).paths.artifacts)
        t0 = time.perf_counter()
        visits, queries, names, cfg = [], {}, None, None
        for h in houses:
            cfg = runner.compose([f"scene={scene}", f"scene.seed={h}", *extra, "runtime.progress=false"])
            validate_nav(cfg.nav)
            runner.configure_threads(cfg)
            arts = runner.run_target(cfg, "localize", report=lambda s: None)
            v, q, names = study_house(cfg, arts, start_m, legacy, max_goals, seed)
            visits += v
            queries.update(q)
        out = dest.path
        out.mkdir(parents=True, exist_ok=True)
        vc = OmegaConf.to_container(cfg.nav.verify, resolve=True)
        start = {k: vc[k] for k, _ in STEPS if k in vc}
        start["distractor_weight"] = float(vc["distractor_weight"]["object"])
        start["image_distractor_weight"] = float(vc["distractor_weight"]["image"])
        res = summarize(visits, queries, names, start)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    table = res.pop("_table")
    res.update({"scene": scene, "houses": houses, "start_m": start_m, "max_goals": max_goals, "overrides": extra, "machine": machine(),
                "seconds": round(time.perf_counter() - t0, 1)})
    tmp = out / "onsite_study.parquet.tmp"
    table.to_parquet(tmp, index=False)
    tmp.replace(out / "onsite_study.parquet")
    res_json = {k: v for k, v in res.items() if k != "lists"}
    write_json(out / "onsite_study.json", res_json)
    md = summary_markdown(res)
    write_text(out / "onsite_study.md", md)
    print(md)
    print(f"written: {out / 'onsite_study.md'} (.json, .parquet){' [published]' if dest.publish else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
