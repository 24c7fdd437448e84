"""Navigation scoring: SPL arithmetic, the view-point rule and the footprint distance on a hand-made scene,
the three success rules (explicit STOP, forced stops), failure types."""

import numpy as np
import pandas as pd
import pytest

from pipeline.nav.score import (aggregate, box_points, failure_type, footprint_distance, footprint_distance_at,
                                footprint_sources, judge,
                                score_subtasks, spl, view_points)
from pipeline.nav.sim import ProceduralSim
from tests.nav.helpers import nav_cfg
from pipeline.world.geometry import Grid, box_mesh
from pipeline.world.render import Renderer


def test_spl_arithmetic():
    s = np.array([1, 1, 0, 1, 1])
    d0 = np.array([2.0, 2.0, 2.0, 0.0, 3.0])
    path = np.array([2.0, 4.0, 1.0, 0.0, 1.5])
    np.testing.assert_allclose(spl(s, d0, path), [1.0, 0.5, 0.0, 1.0, 1.0])


class _BoxSim:
    """A hand-made scene for ProceduralSim.visible_from: a target box and an occluding wall."""

    grid = Grid(-3.0, -3.0, 0.05, (121, 121))
    floor_y = 0.0
    camera_height_m = 0.5
    visible_from = ProceduralSim.visible_from
    geodesic = ProceduralSim.geodesic

    def __init__(self):
        vt, tt = box_mesh(np.array([0.0, 0.0, 0.0]), np.array([0.4, 0.6, 0.4]))      # target, instance 1
        vw, tw = box_mesh(np.array([-2.0, 0.0, -0.6]), np.array([2.4, 2.0, -0.5]))   # wall north of it, instance 2
        v = np.concatenate([vt, vw])
        t = np.concatenate([tt, tw + len(vt)])
        inst = np.array([1] * len(tt) + [2] * len(tw))
        self.renderer = Renderer(v, t, inst, np.ones((len(t), 3)), np.zeros(len(t), np.int16))
        self.navigable = np.ones(self.grid.shape, bool)
        rr, cc = np.mgrid[: self.grid.shape[0], : self.grid.shape[1]]
        x, z = self.grid.to_world(rr, cc)
        inside = lambda lo, hi: (x >= lo[0] - 0.17) & (x <= hi[0] + 0.17) & (z >= lo[1] - 0.17) & (z <= hi[1] + 0.17)
        self.navigable &= ~inside((0.0, 0.0), (0.4, 0.4)) & ~inside((-2.0, -0.6), (2.4, -0.5))


def test_view_point_rule():
    sim = _BoxSim()
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([0.4, 0.6, 0.4])
    vp, fallback = view_points(sim, lo, hi, 1, 1.0)
    assert not fallback and vp.any()
    rr, cc = np.nonzero(vp)
    x, z = sim.grid.to_world(rr, cc)
    assert sim.navigable[rr, cc].all()
    assert (footprint_distance(x, z, lo, hi) <= 1.0 + 1e-9).all()      # within 1.0 m of the footprint
    assert (z > -0.5).all()                                              # never behind the wall
    # a navigable cell south of the target 0.6 m away sees it; one 1.3 m away is too far
    r, c = sim.grid.to_cell(0.2, 1.0)
    assert vp[r, c]
    r, c = sim.grid.to_cell(0.2, 1.7)
    assert not vp[r, c]
    # cells behind the wall (within 1 m of the footprint) are navigable but see only the wall
    r, c = sim.grid.to_cell(0.2, -0.85)
    assert sim.navigable[r, c] and not vp[r, c]


def test_box_points():
    p = box_points(np.zeros(3), np.array([2.0, 2.0, 2.0]))
    assert p.shape == (9, 3) and np.allclose(p[0], 1.0) and np.allclose(np.abs(p[1:] - 1.0), 0.5)


def _row(candidates, rejected=(), outcome="budget", accepted_xz=()):
    return {"candidates": [list(c) for c in candidates], "rejected": list(rejected), "outcome": outcome,
            "accepted_xz": list(accepted_xz)}


def test_failure_types():
    t = [(np.array([0.0, 0.0, 0.0]), np.array([0.5, 1.0, 0.5]))]
    far, near = [5.0, 0.0, 5.0], [1.0, 0.0, 1.0]            # near: 0.71 m from the footprint corner
    assert failure_type(_row([far, far]), t, True, 1.5) == "memory_indexing"
    assert failure_type(_row([far, near], rejected=[2]), t, True, 1.5) == "verification"
    assert failure_type(_row([near], outcome="verified", accepted_xz=[4.0, 4.0]), t, True, 1.5) == "verification"
    assert failure_type(_row([far, near], outcome="budget", accepted_xz=[4.0, 4.0]), t, True, 1.5) == "verification"
    assert failure_type(_row([far, near], rejected=[1]), t, True, 1.5) == "navigation"
    assert failure_type(_row([]), t, False, 1.5) == "navigation"            # frontier: no memory to blame


def test_aggregate_percent_and_average():
    per = pd.DataFrame({"method": ["a"] * 4, "modality": ["object", "object", "text", "image"],
                        "success": [True, False, True, False], "success_strict": [False] * 4,
                        "success_lenient": [True, True, True, False], "stopped": [True, False, True, True],
                        "spl": [0.5, 0.0, 1.0, 0.0], "steps": [10, 200, 20, 200]})
    a = aggregate(per, ["a"]).set_index("modality")
    assert a.loc["object", "sr"] == 50 and a.loc["object", "spl"] == 25 and a.loc["object", "sr_lenient"] == 100
    assert a.loc["average", "sr"] == 50 and a.loc["average", "n"] == 4 and a.loc["average", "spl"] == pytest.approx(37.5)
    assert a.loc["average", "sr_strict"] == 0 and a.loc["average", "sr_lenient"] == 75 and a.loc["average", "stopped"] == 75


# ---------------------------------------------------------------- footprint distance and the three rules
LO, HI = np.array([0.0, 0.0, 0.0]), np.array([0.4, 0.6, 0.4])     # the _BoxSim target (instance 1), footprint [0, .4]^2


def _fields():
    sim = _BoxSim()
    vp, fallback = view_points(sim, LO, HI, 1, 1.0)
    assert not fallback
    return sim, vp, footprint_sources(sim, [(vp, LO, HI)]), sim.geodesic(vp)


def _at(sim, f, x, z):
    r, c = sim.grid.to_cell(x, z)
    return float(f[r, c])


def test_footprint_distance_on_a_hand_made_scene():
    """d_F = geodesic to a view point + that view point's straight offset to the footprint (score.py doc)."""
    sim, vp, src, D = _fields()
    cell = sim.grid.cell_m
    d_f = lambda x, z: footprint_distance_at(sim, src, x, z)
    # south of the target, in the open: the distance to the footprint's edge (z = 0.4), within half a cell
    assert d_f(0.2, 1.2) == pytest.approx(0.8, abs=0.6 * cell)
    assert d_f(0.2, 1.7) == pytest.approx(1.3, abs=0.6 * cell)
    # at view points: their own offset (a sample of them)
    rr, cc = np.nonzero(vp)
    for i in np.random.default_rng(0).choice(len(rr), 25, replace=False):
        x, z = sim.grid.to_world(rr[i], cc[i])
        e = float(footprint_distance(np.float64(x), np.float64(z), LO, HI))
        assert e - 0.6 * cell <= d_f(x, z) <= e + 1e-9
    # behind the wall (z in [-0.6, -0.5], x in [-2, 2.4]): 0.85 m in a straight line, but no source there sees
    # the target, so the distance is the walk around the wall's end
    assert footprint_distance(np.float64(0.2), np.float64(-0.85), LO, HI) == pytest.approx(0.85)
    assert sim.navigable[sim.grid.to_cell(0.2, -0.85)] and d_f(0.2, -0.85) > 3.0
    assert _at(sim, D, 0.2, -0.85) > 2.5                    # the lenient distance walks around the wall too
    # never looser than the distance to the nearest view point (the lenient rule's distance)
    for x, z in [(0.2, 1.7), (-1.0, 1.5), (1.5, 0.2), (0.2, -0.85), (2.6, -1.5)]:
        assert d_f(x, z) >= _at(sim, D, x, z) - 1e-9
    assert np.isinf(d_f(10.0, 10.0))                          # off the grid


def test_footprint_distance_min_over_instances_and_no_sources():
    sim, vp, src, _ = _fields()
    lo2, hi2 = np.array([-1.6, 0.0, 1.6]), np.array([-1.2, 0.6, 2.0])
    r, c = sim.grid.to_cell(-1.4, 2.5)                                        # a source 0.5 m south of box 2
    src2 = np.zeros(sim.grid.shape, bool)
    src2[r, c] = True
    both = footprint_sources(sim, [(vp, LO, HI), (src2, lo2, hi2)])
    assert footprint_distance_at(sim, both, -1.4, 2.5) == pytest.approx(0.5, abs=1e-9)
    assert footprint_distance_at(sim, src, -1.4, 2.5) > 1.0
    for x, z in [(0.2, 1.2), (-1.0, 2.0), (0.9, 2.2)]:
        assert footprint_distance_at(sim, both, x, z) <= footprint_distance_at(sim, src, x, z) + 1e-9
    none = footprint_sources(sim, [(np.zeros(sim.grid.shape, bool), LO, HI)])
    assert np.isinf(footprint_distance_at(sim, none, 0.2, 1.2))


def test_judge_three_rules():
    cfg = nav_cfg()
    assert judge(True, 0.9, 0.2, cfg) == {"success": True, "success_strict": True, "success_lenient": True}
    assert judge(True, 1.1, 0.3, cfg) == {"success": False, "success_strict": False, "success_lenient": True}
    assert judge(False, 0.5, 0.0, cfg) == {"success": False, "success_strict": False, "success_lenient": True}
    assert judge(False, 1.5, 1.2, cfg) == {"success": False, "success_strict": False, "success_lenient": False}


def _stop_row(goal, x, z, stopped, method="lagmemo"):
    return {"method": method, "goal_id": goal, "episode": 0, "subtask": 0, "modality": "object", "steps": 200 - 100 * stopped,
            "path_m": 2.0, "start_x": 0.2, "start_z": 2.6, "start_yaw": 0.0, "stop_x": x, "stop_z": z, "stopped": stopped,
            "outcome": "verified" if stopped else "budget", "candidates": [[0.2, 0.3, 0.2]], "rejected": [],
            "accepted_xz": [0.2, 0.2] if stopped else []}


def test_stop_inside_and_outside_and_a_forced_stop_at_the_limit():
    sim = _BoxSim()
    goals = pd.DataFrame({"goal_id": ["g"], "instance_ids": [[1]]})
    boxes = {1: (LO, HI)}
    cfg = nav_cfg()
    rows = pd.DataFrame([_stop_row("g", 0.2, 1.2, True),     # STOP 0.8 m from the footprint: success
                         _stop_row("g", 0.2, 1.7, True),     # STOP 1.3 m from it: only the lenient rule counts it
                         _stop_row("g", 0.2, 1.2, False),    # the step limit spent 0.8 m from it: a forced stop
                         _stop_row("g", 0.2, 2.6, False)])   # forced, far: fails everywhere
    per, _ = score_subtasks(rows, goals, sim, boxes, cfg.methods, cfg)
    assert per["success"].tolist() == [True, False, False, False]
    assert per["success_lenient"].tolist() == [True, True, True, False]
    assert per["success_strict"].tolist() == [True, False, False, False]       # 0.8 m from the footprint is a view point
    assert per.loc[0, "d_stop"] == 0.0 and per.loc[0, "d_stop_footprint"] == pytest.approx(0.8, abs=0.06)
    assert per.loc[1, "d_stop_footprint"] > 1.0 and per.loc[1, "d_stop"] <= 1.0
    assert per.loc[0, "spl"] > 0 and (per.loc[1:, "spl"] == 0).all()          # SPL follows the primary rule
    # a primary miss has a failure type; the forced stops with a right candidate accepted are navigation failures
    assert per.loc[0, "failure"] == "" and set(per.loc[1:, "failure"]) == {"navigation"}
