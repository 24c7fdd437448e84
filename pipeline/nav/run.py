"""The glue of the ``navigate`` and ``score_nav`` stages: artifacts in, tables out (no algorithm here)."""

from __future__ import annotations

import time

import numpy as np
import pandas as pd

from pipeline.errors import UserError


def _fixed_list(col) -> np.ndarray:
    from pipeline.baselines.vlmaps.io import fixed_list_to_numpy

    return fixed_list_to_numpy(col)


def start_pose(c2w: np.ndarray) -> tuple[float, float, float]:
    """(x, z, yaw_deg) of the last finite recorded camera pose (where the exploration ended)."""
    ok = np.isfinite(c2w).all(axis=(1, 2))
    if not ok.any():
        raise UserError("explore artifact has no finite pose; rerun the explore stage")
    m = c2w[np.nonzero(ok)[0][-1]]
    fwd = m[:3, 2]                                  # RDF camera +z (forward) in world
    yaw = float(np.degrees(np.arctan2(-fwd[0], -fwd[2]))) % 360.0
    return float(m[0, 3]), float(m[2, 3]), round(yaw, 6)


def build_sim(scene, explore_cfg, on_observe=None):
    from pipeline.nav.sim import ProceduralSim
    from pipeline.world.house import generate_house

    if scene.kind != "procedural":
        raise UserError(f"scene {scene.name}: navigation needs a simulator; only procedural scenes have one")
    return ProceduralSim(generate_house(scene), scene, explore_cfg, on_observe=on_observe)


def candidate_table(pred: pd.DataFrame, source: str, methods_run: list[str], top_k: int) -> dict:
    """goal_id -> [K, 3] candidates of the localize method behind ``source`` (lagmemo / vlmaps), rank order."""
    if source == "lagmemo":
        name = next((m for m in methods_run if m.startswith("lagmemo")), None)
    else:
        name = source if source in methods_run else None
    if name is None:
        raise UserError(f"localize has no {source} predictions (localize.methods={methods_run}); add {source} to "
                        "localize.methods")
    p = pred[(pred["method"] == name) & (pred["rank"] <= top_k)].sort_values(["goal_id", "rank"])
    return {gid: g[["x", "y", "z"]].to_numpy(np.float64) for gid, g in p.groupby("goal_id", sort=False)}


def oracle_candidates(goals: pd.DataFrame) -> dict:
    """Ground truth (the oracle only): every target position of each goal."""
    from pipeline.world.tables import goal_positions

    return {str(r.goal_id): goal_positions(r.positions) for r in goals.itertuples()}


def navigate(ctx, on_observe=None) -> dict:
    from pipeline.nav.config import method_names, reads_ground_truth
    from pipeline.nav.episodes import query_view, run_method, select_subtasks
    from pipeline.nav.maps import map_from_exploration
    from pipeline.nav.verify import Verifier
    from pipeline.perception import build_encoder, build_segmenter
    from pipeline.perception import reads_ground_truth as perception_gt
    from pipeline.world.geometry import Grid
    from pipeline.world.tables import c2w_from_trajectory
    from pipeline.camera import Intrinsics

    nav, scene, ex, perc = ctx.cfg.nav, ctx.cfg.scene, ctx.cfg.explore, ctx.cfg.perception
    explore, goals_art, loc = ctx.inputs["explore"], ctx.inputs["goals"], ctx.inputs["localize"]
    if perception_gt(segmenter=perc.segmenter, encoder=perc.encoder):
        raise UserError(f"perception.segmenter={perc.segmenter} / encoder={perc.encoder} read the simulator's instance "
                        "buffer; navigation verifies from pixels only: use perception=default or fast")
    goals = goals_art.table("goals")
    queries = select_subtasks(query_view(goals), int(nav.max_episodes), int(nav.max_subtasks))
    gimg = goals_art.zarr("goal_images")["rgb"] if (goals_art.path / "goal_images.zarr").exists() else None
    emb_t = loc.arrow("goal_embeddings")
    embeddings = dict(zip(emb_t.column("goal_id").to_pylist(), _fixed_list(emb_t.column("embedding"))))
    pred = loc.table("predictions")
    methods_run = list(loc.attrs.get("methods", list(dict.fromkeys(pred["method"]))))

    m = explore.zarr("map")
    grid = Grid(float(m.attrs["origin_xz"][0]), float(m.attrs["origin_xz"][1]), float(m.attrs["cell_m"]),
                tuple(int(v) for v in m.attrs["shape"]))
    c2w = c2w_from_trajectory(explore.arrow("trajectory"))
    intr = Intrinsics.from_dict(explore.attrs["intrinsics"])
    t0 = time.perf_counter()
    base = map_from_exploration(explore.zarr("frames")["depth"], c2w, grid, ex, float(explore.attrs["floor_y"]), intr,
                                nav.map, progress=ctx.progress)
    map_s = time.perf_counter() - t0
    start = start_pose(c2w)
    sim = build_sim(scene, ex, on_observe)
    if (sim.intrinsics.width, sim.intrinsics.height) != (intr.width, intr.height):
        raise UserError(f"explore frames are {intr.width}x{intr.height} but the scene camera renders "
                        f"{sim.intrinsics.width}x{sim.intrinsics.height}; rerun explore")
    verifier = Verifier(build_segmenter(perc, intrinsics=sim.intrinsics), build_encoder(perc), nav.verify)

    subs, steps, timing, gt = [], [], {}, {}
    for name in method_names(nav):
        mc = nav.methods[name]
        src = str(mc.candidates)
        gt[name] = reads_ground_truth(mc)
        if src == "none":
            cands = {}
        elif src == "oracle":
            cands = oracle_candidates(goals)
        else:
            cands = candidate_table(pred, src, methods_run, int(nav.top_k))
        t1 = time.perf_counter()
        res = run_method(name, bool(mc.verify), queries, cands, embeddings, gimg, sim, base, start, nav,
                         verifier if mc.verify else None, float(ex.turn_deg), int(ex.min_frontier_cells),
                         progress=ctx.progress)
        subs.append(res.subtasks)
        steps.append(res.steps)
        n_steps = int(res.subtasks["steps"].sum())
        timing[name] = {"seconds": round(time.perf_counter() - t1, 3), "steps": n_steps,
                        "ms_per_step": round((time.perf_counter() - t1) * 1e3 / max(n_steps, 1), 3),
                        "plan_ms_median": round(float(np.median(res.plan_ms)), 3) if len(res.plan_ms) else None,
                        "plan_ms_p95": round(float(np.percentile(res.plan_ms, 95)), 3) if len(res.plan_ms) else None,
                        "n_fmm": int(len(res.fmm_ms))}
    sub = pd.concat(subs, ignore_index=True)
    ctx.out.write_table("subtasks", sub)
    ctx.out.write_table("steps", pd.concat(steps, ignore_index=True))
    ctx.out.attrs.update({"methods": method_names(nav), "reads_ground_truth": gt, "start_pose": list(start),
                          "n_subtasks": int(len(queries)), "timing": timing, "map_rebuild_s": round(map_s, 3),
                          "localize_methods": methods_run})
    return {"n_subtasks": int(len(queries)), "methods": method_names(nav),
            "outcomes": sub.groupby("method")["outcome"].value_counts().unstack(fill_value=0).to_dict("index")}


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
                                                          "accepted_xz", "scan_points"]))
    ctx.out.write_table("scores", agg)
    ctx.out.write_table("failures", fails)
    steps = navi.table("steps")
    pngs = topdown_runs(ctx.out, explore, per, steps, goals, methods, int(nav.plot_subtasks))
    strips = frame_strip(ctx.out, sim, per, steps, methods)
    gt = navi.attrs.get("reads_ground_truth", {})
    ctx.out.file("report.md").write_text(nav_report(ctx.scene, agg, fails, gt, navi.attrs, info, pngs + strips))
    table = {f"{r.method}/{r.modality}": {"sr": None if np.isnan(r.sr) else round(float(r.sr), 2),
                                           "spl": None if np.isnan(r.spl) else round(float(r.spl), 2)}
             for r in agg.itertuples()}
    ctx.out.attrs.update({"methods": methods, "scores": table, "reads_ground_truth": gt,
                          "view_point_fallback": info["view_point_fallback"]})
    return {"scores": table}
