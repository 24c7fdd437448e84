"""Navigation benchmark: cost of one navigation step and of the planner alone.

1. Per step on the demo house (quick: tiny) with the default sensor (160x120; quick 80x60): render,
   map update, plan and verification, each timed around its call while the memory-guided policy
   drives to candidates (navigable cells drawn with a fixed seed) and scans them (classical
   segmenter + tinyvlm on every scan frame). "render" is the ray cast (depth and instances); a frame's
   colour is computed when something reads it, i.e. inside verification. Verification is amortised: its
   total time over all steps. Median and p95 ms per step.
2. The planner alone on a 48 m x 48 m map at 5 cm (960 x 960 cells; quick: 24 m) with walls and
   doors: per-step planner time (replan-on-need FMM + ring look-up) while driving across the map,
   and the time of one full-map FMM field (the worst case, paid on a replan whose window has no path).

Library calls only (no artifact cache). The load average at the start is recorded: figures taken beside other work are slower.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from pipeline.studies import bench_results

ROOT = Path(__file__).resolve().parents[1]


def _timed(obj, name, bucket):
    f = getattr(obj, name)

    def wrap(*a, **k):
        t0 = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            bucket.append((time.perf_counter() - t0) * 1e3)

    setattr(obj, name, wrap)


def _stats(v) -> dict:
    v = np.asarray(v, float)
    return {"n": int(len(v)), "median_ms": round(float(np.median(v)), 3) if len(v) else None,
            "p95_ms": round(float(np.percentile(v, 95)), 3) if len(v) else None,
            "mean_ms": round(float(np.mean(v)), 3) if len(v) else None}


def per_step(quick: bool) -> dict:
    from omegaconf import OmegaConf

    from pipeline.nav.config import NavConfig
    from pipeline.nav.maps import NavMap, mapper_for
    from pipeline.nav.policy import Navigator
    from pipeline.nav.sim import AgentView, ProceduralSim
    from pipeline.nav.verify import GoalQuery, build_verifier
    from pipeline.world.config import SceneConfig
    from pipeline.world.house import generate_house

    sc = SceneConfig(name="tiny", n_rooms=2, area_m2=30.0, aspect_max=1.4) if quick else SceneConfig()
    if quick:
        sc.camera.resolution_scale = 0.125
    from pipeline.runner import compose

    cfg = compose([])                        # the default explore / nav / perception (classical + tinyvlm)
    ex, nav, pc = cfg.explore, cfg.nav, cfg.perception
    house = generate_house(sc)
    sim = ProceduralSim(house, sc, ex)
    ver = build_verifier(pc, nav.verify, sim.intrinsics)    # the navigate stage's: gated scans at candidates
    render, update, plan, verify = [], [], [], []
    _timed(sim, "observe", render)
    _timed(ver, "check", verify)                           # frontier frames (and ungated scans)
    _timed(ver, "check_gated", verify)                     # scan frames at a candidate
    rng = np.random.default_rng(0)
    rr, cc = np.nonzero(sim.navigable)
    n_goals = 3 if quick else 6
    steps = 0
    t_all = time.perf_counter()
    for ep in range(2 if quick else 3):
        i = rng.integers(len(rr))
        x0, z0 = house.grid.to_world(rr[i], cc[i])
        agent = AgentView(sim)
        agent.reset(float(x0), float(z0), 0.0)
        m = NavMap(house.grid, mapper_for(house.grid, ex, house.floor_y, sim.intrinsics, nav.map.ray_stride),
                   float(ex.base_radius_m), nav.map)
        _timed(m, "update", update)
        navi = Navigator(agent, m, nav, ver, float(ex.turn_deg), int(ex.min_frontier_cells))
        _timed(navi.planner, "act", plan)
        navi.observe_and_map()
        j = rng.integers(len(rr), size=n_goals)
        cands = np.stack([*house.grid.to_world(rr[j], cc[j])], 1)
        cands = np.stack([cands[:, 0], np.full(len(j), 0.5), cands[:, 1]], 1)
        q = GoalQuery(f"bench{ep}", "object", np.asarray(ver.encoder.encode_text(["a chair"])[0], np.float32))
        out = navi.run(q, cands, True)
        steps += out.steps
    wall = time.perf_counter() - t_all
    n = max(steps, 1)
    per = {"render": _stats(render), "map_update": _stats(update), "plan": _stats(plan), "verify_call": _stats(verify)}
    total = (sum(render) + sum(update) + sum(plan) + sum(verify)) / n
    return {"scene": sc.name, "frame": f"{sim.intrinsics.width}x{sim.intrinsics.height}", "steps": steps,
            "wall_s": round(wall, 2), "wall_ms_per_step": round(wall * 1e3 / n, 2),
            "components": per, "verify_amortised_ms_per_step": round(sum(verify) / n, 2),
            "sum_ms_per_step": round(total, 2)}


def planner_alone(quick: bool) -> dict:
    from omegaconf import OmegaConf

    from pipeline.nav.config import NavConfig
    from pipeline.nav.planner import FMMPlanner, StuckMonitor, distance_field
    from pipeline.world.agent import Agent, AgentState
    from pipeline.world.geometry import Grid

    size_m = 24.0 if quick else 48.0
    n = int(size_m / 0.05)
    from pipeline.runner import compose

    nav = compose([]).nav
    g = Grid(0.0, 0.0, 0.05, (n, n))
    occ = np.zeros((n, n), bool)
    occ[[0, -1], :] = occ[:, [0, -1]] = True
    room = int(6.0 / 0.05)
    for k in range(room, n, room):       # a grid of 6 m rooms, a 1 m door in the middle of every wall
        occ[k, :] = occ[:, k] = True
        for d in range(room // 2, n, room):
            occ[k, d - 10: d + 10] = False
            occ[d - 10: d + 10, k] = False
    from scipy import ndimage

    from pipeline.world.geometry import disk

    blocked = ndimage.binary_dilation(occ, structure=disk(0.22 / 0.05))
    trav = ~blocked
    goal = np.zeros((n, n), bool)
    goal[n - room // 2, n - room // 2] = True
    t0 = time.perf_counter()
    full = distance_field(trav, goal, 0.05)
    full_ms = (time.perf_counter() - t0) * 1e3
    p = FMMPlanner(g, nav.planner)
    p.set_goal(goal)
    st = AgentState(*g.to_world(room // 2, room // 2), 180.0)
    agent = Agent(st, ~ndimage.binary_dilation(occ, structure=disk(0.17 / 0.05)), g)
    empty = np.zeros((0, 2), np.int64)
    steps, res = 0, ""
    t_all = time.perf_counter()
    while steps < 2000:
        a = p.act(lambda: trav, st.x, st.z, st.yaw_deg, empty)
        if a in ("reached", "unreachable"):
            res = a
            break
        agent.step(a)
        steps += 1
    wall = time.perf_counter() - t_all

    # the same drive on a map revealed as it goes: obstacles within 5 m of the agent become known each
    # step (as depth would show them), so the planner must decide every step whether to replan
    from pipeline.camera import Intrinsics
    from pipeline.nav.maps import NavMap, mapper_for
    from pipeline.world.config import ExploreConfig

    ecfg = OmegaConf.structured(ExploreConfig)
    nm = NavMap(g, mapper_for(g, ecfg, 0.0, Intrinsics(8, 6, 4.0, 4.0, 3.5, 2.5)), 0.17, nav.map)
    p2 = FMMPlanner(g, nav.planner)
    p2.set_goal(goal)
    st2 = AgentState(*g.to_world(room // 2, room // 2), 180.0)
    agent2 = Agent(st2, agent.navigable, g)
    R = int(5.0 / 0.05)
    stuck = StuckMonitor(nav.planner, 30.0)
    queue: list[str] = []
    steps2, res2, reveal_ms = 0, "", []
    t2 = time.perf_counter()
    while steps2 < 3000:
        t0 = time.perf_counter()
        r, c = g.to_cell(st2.x, st2.z)
        sl = (slice(max(r - R, 0), r + R + 1), slice(max(c - R, 0), c + R + 1))
        new = np.argwhere(occ[sl] & ~nm.mapper.occupied[sl]) + np.array([sl[0].start, sl[1].start])
        nm.mapper.occupied[new[:, 0], new[:, 1]] = True
        nm._note(nm._stamp(new))
        reveal_ms.append((time.perf_counter() - t0) * 1e3)
        if queue:
            a = queue.pop(0)
        else:
            a = p2.act(lambda: nm.traversable(st2.x, st2.z), st2.x, st2.z, st2.yaw_deg, nm.take_new_blocked())
        if a in ("reached", "unreachable"):
            res2 = a
            break
        col = agent2.step(a)
        if col:
            nm.mark_collision(st2.x, st2.z, st2.yaw_deg)
        queue += stuck.record(a, col)
        steps2 += 1
    wall2 = time.perf_counter() - t2
    revealed = {"collisions_recoveries": stuck.n_recoveries, "steps": steps2, "result": res2, "plan_per_step": _stats(p2.plan_ms), "n_fmm": p2.n_fmm,
                "fmm": _stats(p2.fmm_ms), "map_reveal_per_step": _stats(reveal_ms),
                "wall_ms_per_step": round(wall2 * 1e3 / max(steps2, 1), 3)}
    return {"revealed": revealed, "map_m": size_m, "cells": f"{n}x{n}", "steps": steps, "result": res,
            "plan_per_step": _stats(p.plan_ms), "n_fmm": p.n_fmm, "fmm": _stats(p.fmm_ms),
            "full_map_fmm_ms": round(full_ms, 1), "wall_ms_per_step": round(wall * 1e3 / max(steps, 1), 3),
            "straight_line_m": round(float(np.hypot(*(np.array(g.to_world(n - room // 2, n - room // 2)) -
                                                       np.array(g.to_world(room // 2, room // 2))))), 1)}


def main(quick: bool = False, results_dir: Path | None = None) -> str:
    import os

    load = os.getloadavg()[0]
    res = {"quick": quick, "load_1min": round(load, 1), "planner": planner_alone(quick), "per_step": per_step(quick)}
    out_dir = bench_results(results_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "nav.json").write_text(json.dumps(res, indent=1))
    pl, ps = res["planner"], res["per_step"]
    c = ps["components"]
    lines = [
        "## Navigation (`make bench ARGS=only=nav`)", "",
        f"1-minute load average {res['load_1min']} at the start, 2-core machine "
        "(nothing else running when the README figures were taken)." + (" Quick mode." if quick else ""), "",
        f"Planner alone, {pl['map_m']:.0f} m map at 5 cm ({pl['cells']} cells, 6 m rooms with 1 m doors), "
        f"{pl['steps']} steps across it ({pl['result']}): planner per step median {pl['plan_per_step']['median_ms']} ms, "
        f"p95 {pl['plan_per_step']['p95_ms']} ms, mean {pl['plan_per_step']['mean_ms']} ms; {pl['n_fmm']} FMM fields "
        f"(windowed, median {pl['fmm']['median_ms']} ms); one full-map FMM field {pl['full_map_fmm_ms']} ms.", "",
        f"The same drive with the map revealed as it goes (obstacles within 5 m become known each step): "
        f"{pl['revealed']['steps']} steps ({pl['revealed']['result']}), planner per step median "
        f"{pl['revealed']['plan_per_step']['median_ms']} ms, p95 {pl['revealed']['plan_per_step']['p95_ms']} ms, mean "
        f"{pl['revealed']['plan_per_step']['mean_ms']} ms; {pl['revealed']['n_fmm']} FMM fields (median "
        f"{pl['revealed']['fmm']['median_ms']} ms, p95 {pl['revealed']['fmm']['p95_ms']} ms).", "",
        f"Per step on the {ps['scene']} house ({ps['frame']}), {ps['steps']} steps of candidate search with scans:", "",
        "| part | median ms | p95 ms | calls |", "|---|---|---|---|",
    ]
    for k in ("render", "map_update", "plan", "verify_call"):
        lines.append(f"| {k} | {c[k]['median_ms']} | {c[k]['p95_ms']} | {c[k]['n']} |")
    lines += ["", f"Verification amortised: {ps['verify_amortised_ms_per_step']} ms per step; sum of the parts "
              f"{ps['sum_ms_per_step']} ms per step; wall {ps['wall_ms_per_step']} ms per step."]
    return "\n".join(lines) + "\n"
