"""Navigation scoring: SPL arithmetic, the view-point rule on a hand-made scene, failure types."""

import numpy as np
import pandas as pd
import pytest

from pipeline.nav.score import aggregate, box_points, failure_type, footprint_distance, spl, view_points
from pipeline.nav.sim import ProceduralSim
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
                        "spl": [0.5, 0.0, 1.0, 0.0], "steps": [10, 200, 20, 200]})
    a = aggregate(per, ["a"]).set_index("modality")
    assert a.loc["object", "sr"] == 50 and a.loc["object", "spl"] == 25
    assert a.loc["average", "sr"] == 50 and a.loc["average", "n"] == 4 and a.loc["average", "spl"] == pytest.approx(37.5)
