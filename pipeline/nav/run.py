"""The glue of the ``navigate`` and ``score_nav`` stages: artifacts in, tables out (no algorithm here)."""

from __future__ import annotations

import time

import numpy as np
import pandas as pd

from pipeline.errors import UserError


def _fixed_list(col) -> np.ndarray:
    from pipeline.baselines.vlmaps.io import fixed_list_to_numpy

    return fixed_list_to_numpy(col)


def build_sim(scene, explore_cfg, on_observe=None):
    from pipeline.nav.sim import ProceduralSim
    from pipeline.world.house import generate_house

    if scene.kind != "procedural":
        raise UserError(f"scene {scene.name}: navigation needs a simulator; only procedural scenes have one")
    return ProceduralSim(generate_house(scene), scene, explore_cfg, on_observe=on_observe)


def localize_candidates(loc) -> tuple[pd.DataFrame, list[str]]:
    """(the navigation candidate lists of a ``localize`` artifact, the localize methods run):
    ``candidates.parquet`` (``localize.nav_candidates`` per goal and method, spaced
    ``localize.candidate_spacing_m`` apart, the predictions' columns)."""
    if not (loc.path / "candidates.parquet").exists():
        raise UserError(f"localize artifact {loc.path} has no candidates.parquet; rerun the localize stage")
    cand = loc.table("candidates")
    return cand, list(loc.attrs.get("methods", list(dict.fromkeys(cand["method"]))))


def candidate_table(pred: pd.DataFrame, source: str, methods_run: list[str], top_k: int) -> dict:
    """goal_id -> [K, 4] candidates (world x, y, z and the method's retrieval score) of the localize method
    behind ``source`` (lagmemo / vlmaps), rank order."""
    if source == "lagmemo":
        name = next((m for m in methods_run if m.startswith("lagmemo")), None)
    else:
        name = source if source in methods_run else None
    if name is None:
        raise UserError(f"localize has no {source} predictions (localize.methods={methods_run}); add {source} to "
                        "localize.methods")
    p = pred[(pred["method"] == name) & (pred["rank"] <= top_k)].sort_values(["goal_id", "rank"])
    return {gid: g[["x", "y", "z", "score"]].to_numpy(np.float64) for gid, g in p.groupby("goal_id", sort=False)}


def true_instances(goals: pd.DataFrame) -> dict:
    """Ground truth (the two oracles only): goal_id -> [M, 3] every target instance position of the goal
    (ordered per subtask by ground-plane distance from its start, :func:`pipeline.nav.episodes.order_candidates`)."""
    from pipeline.world.tables import goal_positions

    return {str(r.goal_id): goal_positions(r.positions) for r in goals.itertuples()}


def agent_inputs(explore, goals_art, loc, explore_cfg, map_cfg, progress: bool = False) -> tuple:
    """What the agent starts from, read from the artifacts: (goal pictures [N, h, w, 3] or None, goal
    embeddings {goal_id: [D]}, localize's candidate table, the localize methods run, the start map
    rebuilt from the exploration's depth and poses (:func:`pipeline.nav.maps.map_from_exploration`),
    the exploration's intrinsics)."""
    from pipeline.camera import Intrinsics
    from pipeline.nav.maps import map_from_exploration
    from pipeline.world.geometry import Grid
    from pipeline.world.tables import c2w_from_trajectory

    gimg = goals_art.zarr("goal_images")["rgb"] if (goals_art.path / "goal_images.zarr").exists() else None
    emb_t = loc.arrow("goal_embeddings")
    embeddings = dict(zip(emb_t.column("goal_id").to_pylist(), _fixed_list(emb_t.column("embedding"))))
    cand, methods_run = localize_candidates(loc)
    m = explore.zarr("map")
    grid = Grid(float(m.attrs["origin_xz"][0]), float(m.attrs["origin_xz"][1]), float(m.attrs["cell_m"]),
                tuple(int(v) for v in m.attrs["shape"]))
    intr = Intrinsics.from_dict(explore.attrs["intrinsics"])
    base = map_from_exploration(explore.zarr("frames")["depth"], c2w_from_trajectory(explore.arrow("trajectory")), grid,
                                explore_cfg, float(explore.attrs["floor_y"]), intr, map_cfg, progress=progress)
    return gimg, embeddings, cand, methods_run, base, intr


def navigate(ctx, on_observe=None) -> dict:
    from pipeline.nav.config import GT_CANDIDATE_SOURCES, candidate_order, method_names, reads_ground_truth
    from pipeline.nav.episodes import query_view, run_method, select_subtasks, start_poses
    from pipeline.nav.verify import build_verifier
    from pipeline.perception import reads_ground_truth as perception_gt

    nav, scene, ex, perc = ctx.cfg.nav, ctx.cfg.scene, ctx.cfg.explore, ctx.cfg.perception
    explore, goals_art, loc = ctx.inputs["explore"], ctx.inputs["goals"], ctx.inputs["localize"]
    if perception_gt(segmenter=perc.segmenter, encoder=perc.encoder):
        raise UserError(f"perception.segmenter={perc.segmenter} / encoder={perc.encoder} read the simulator's instance "
                        "buffer; navigation verifies from pixels only: use perception=default or fast")
    goals = goals_art.table("goals")
    queries = select_subtasks(query_view(goals), int(nav.max_episodes), int(nav.max_subtasks))
    t0 = time.perf_counter()
    gimg, embeddings, pred, methods_run, base, intr = agent_inputs(explore, goals_art, loc, ex, nav.map, ctx.progress)
    map_s = time.perf_counter() - t0
    sim = build_sim(scene, ex, on_observe)
    # experiment setup (not agent input): start poses on the simulator's true navigable grid, reachable to the
    # explored map, from (nav.start_seed, scene.seed, episode) only: the same for every method
    if not (sim.grid.shape == base.grid.shape and np.allclose([sim.grid.origin_x, sim.grid.origin_z, sim.grid.cell_m],
                                                           [base.grid.origin_x, base.grid.origin_z, base.grid.cell_m])):
        raise UserError(f"explore's map grid {base.grid.to_dict()} differs from the house's {sim.grid.to_dict()}; rerun explore")
    episodes = [int(e) for e in dict.fromkeys(queries["episode"])]
    starts = start_poses(sim.navigable, base.explored, sim.grid, episodes, int(nav.start_seed), int(scene.seed))
    if (sim.intrinsics.width, sim.intrinsics.height) != (intr.width, intr.height):
        raise UserError(f"explore frames are {intr.width}x{intr.height} but the scene camera renders "
                        f"{sim.intrinsics.width}x{sim.intrinsics.height}; rerun explore")
    verifier = build_verifier(perc, nav.verify, sim.intrinsics)

    gt, units = {}, []       # units: (method, verify, queries of one episode, candidates, order, keep)
    for name in method_names(nav):
        mc = nav.methods[name]
        src = str(mc.candidates)
        gt[name] = reads_ground_truth(mc)
        if src == "none":
            cands = {}
        elif src in GT_CANDIDATE_SOURCES:
            cands = true_instances(goals)
        else:
            cands = candidate_table(pred, src, methods_run, int(nav.top_k))
        order, keep = candidate_order(src)
        for _, q in queries.groupby("episode", sort=False):
            units.append((name, bool(mc.verify), q, cands, order, keep))
    workers = min(int(nav.workers) or int(ctx.cfg.runtime.workers), len(units))
    t_all = time.perf_counter()
    if workers <= 1 or on_observe is not None:         # in process (a hook cannot cross processes)
        runs = [_timed(run_method, n, v, q, c, embeddings, gimg, sim, base, starts, nav, verifier if v else None,
                       float(ex.turn_deg), int(ex.min_frontier_cells), progress=ctx.progress, order=o, keep=k)
                for n, v, q, c, o, k in units]
    else:
        runs = _run_parallel(units, workers, (scene, ex, perc, nav.verify, base),
                             (embeddings, gimg, starts, nav, float(ex.turn_deg), int(ex.min_frontier_cells)), ctx.progress)
    wall_s = time.perf_counter() - t_all
    subs, steps, timing = [], [], {}
    for name in method_names(nav):
        mine = [r for (n, *_), r in zip(units, runs) if n == name]
        res = _concat_runs([r for r, _ in mine])
        subs.append(res.subtasks)
        steps.append(res.steps)
        n_steps = int(res.subtasks["steps"].sum())
        secs = sum(s for _, s in mine)
        timing[name] = {"seconds": round(secs, 3), "steps": n_steps,
                        "ms_per_step": round(secs * 1e3 / max(n_steps, 1), 3),
                        "plan_ms_median": round(float(np.median(res.plan_ms)), 3) if len(res.plan_ms) else None,
                        "plan_ms_p95": round(float(np.percentile(res.plan_ms, 95)), 3) if len(res.plan_ms) else None,
                        "n_fmm": int(len(res.fmm_ms))}
    sub = pd.concat(subs, ignore_index=True)
    ctx.out.write_table("subtasks", sub)
    ctx.out.write_table("steps", pd.concat(steps, ignore_index=True))
    ctx.out.attrs.update({"methods": method_names(nav), "reads_ground_truth": gt,
                          "start_poses": {str(e): list(p) for e, p in starts.items()}, "start_seed": int(nav.start_seed),
                          "n_subtasks": int(len(queries)), "timing": timing, "map_rebuild_s": round(map_s, 3),
                          "workers": max(workers, 1), "navigate_wall_s": round(wall_s, 3),
                          "localize_methods": methods_run})
    return {"n_subtasks": int(len(queries)), "methods": method_names(nav),
            "outcomes": sub.groupby("method")["outcome"].value_counts().unstack(fill_value=0).to_dict("index")}


def _timed(fn, *a, **k):
    t0 = time.perf_counter()
    r = fn(*a, **k)
    return r, time.perf_counter() - t0


def _concat_runs(runs: list):
    from pipeline.nav.episodes import MethodRun

    return MethodRun(pd.concat([r.subtasks for r in runs], ignore_index=True),
                     pd.concat([r.steps for r in runs], ignore_index=True),
                     np.concatenate([r.plan_ms for r in runs]), np.concatenate([r.fmm_ms for r in runs]))


_WORKER: dict = {}


def _worker_init(scene, explore_cfg, perc, nav_verify, base) -> None:
    """A navigation worker process: one thread, its own simulator and verifier (built as in process)."""
    import torch

    from pipeline.nav.verify import build_verifier

    torch.set_num_threads(1)
    sim = build_sim(scene, explore_cfg)
    _WORKER.update(sim=sim, base=base, verifier=build_verifier(perc, nav_verify, sim.intrinsics))


def _worker_run(name, verify, queries, cands, order, keep, embeddings, gimg, starts, nav, turn_deg, min_frontier_cells):
    from pipeline.nav.episodes import run_method

    w = _WORKER
    return _timed(run_method, name, verify, queries, cands, embeddings, gimg, w["sim"], w["base"], starts, nav,
                  w["verifier"] if verify else None, turn_deg, min_frontier_cells, order=order, keep=keep)


def _run_parallel(units, workers: int, init_args: tuple, run_args: tuple, progress: bool) -> list:
    """[(MethodRun, seconds)] of every (method, episode) unit, in ``units`` order, on ``workers`` spawned
    processes (``init_args`` for :func:`_worker_init`; ``run_args`` = embeddings, goal images, start poses,
    nav config, turn, min frontier cells). Each episode starts from its own copy of the start map and its
    start pose, so the results are the in-process ones (a test compares the two). The workers die with
    this process (:func:`pipeline.workers.process_pool`): a killed run leaves none behind."""
    from concurrent.futures import as_completed

    from tqdm import tqdm

    from pipeline.workers import process_pool

    embeddings, gimg, *rest = run_args
    gimg = None if gimg is None else np.asarray(gimg[:])        # the zarr array, read once for pickling
    out = [None] * len(units)
    with process_pool(workers, _worker_init, init_args) as ex:
        futs = {ex.submit(_worker_run, n, v, q, c, o, k, embeddings, gimg, *rest): i
                for i, (n, v, q, c, o, k) in enumerate(units)}
        for f in tqdm(as_completed(futs), total=len(futs), desc=f"navigate ({workers} workers)", disable=not progress):
            out[futs[f]] = f.result()
    return out


def score_nav(ctx) -> dict:
    from pipeline.nav.plots import frame_strip, topdown_runs
    from pipeline.nav.report import nav_report
    from pipeline.nav.score import aggregate, failure_table, score_subtasks

    nav = ctx.cfg.nav
    navi, goals_art, explore = ctx.inputs["navigate"], ctx.inputs["goals"], ctx.inputs["explore"]
    goals = goals_art.table("goals")
    subtasks = navi.table("subtasks")
    methods = list(navi.attrs["methods"])
    sim = build_sim(ctx.cfg.scene, ctx.cfg.explore)
    boxes = {int(i.instance_id): (np.asarray(i.box_min, float), np.asarray(i.box_max, float)) for i in sim.house.instances}
    per, info = score_subtasks(subtasks, goals, sim, boxes, nav.methods, nav)
    agg = aggregate(per, methods)
    fails = failure_table(per, methods)
    ctx.out.write_table("per_subtask", per.drop(columns=["candidates", "tried", "scanned", "rejected", "unreachable",
                                                          "accepted_xz", "scan_points", "visited"]))
    ctx.out.write_table("scores", agg)
    ctx.out.write_table("failures", fails)
    steps = navi.table("steps")
    gt = navi.attrs.get("reads_ground_truth", {})
    pngs = topdown_runs(ctx.out, explore, per, steps, goals, methods, int(nav.plot_subtasks), gt)
    strips = frame_strip(ctx.out, sim, per, steps, methods)
    ctx.out.file("report.md").write_text(nav_report(ctx.scene, agg, fails, gt, navi.attrs, info, pngs + strips,
                                                         (float(nav.success_m), float(nav.success_strict_m),
                                                          float(nav.success_lenient_m))))
    rnd = lambda v: None if np.isnan(v) else round(float(v), 2)
    table = {f"{r.method}/{r.modality}": {"sr": rnd(r.sr), "sr_strict": rnd(r.sr_strict), "sr_lenient": rnd(r.sr_lenient),
                                           "spl": rnd(r.spl)}
             for r in agg.itertuples()}
    ctx.out.attrs.update({"methods": methods, "scores": table, "reads_ground_truth": gt,
                          "view_point_fallback": info["view_point_fallback"]})
    return {"scores": table}
