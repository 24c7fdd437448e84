"""Episodes on hand-made grids: seeded start poses (navigable, reachable to the explored map, the same for
every method, different across episodes), explicit STOP against the step limit, the oracles' candidate order."""

import numpy as np
import pandas as pd
import pytest
from scipy import ndimage

from pipeline.errors import UserError
from pipeline.nav.config import (candidate_order, ground_truth_methods, reads_ground_truth, require_no_ground_truth,
                                 validate_nav)
from pipeline.nav.episodes import order_candidates, run_method, start_poses

from tests.nav.helpers import CELL, GridSim, cell_xz, empty_map, grid_for, nav_cfg, world


def two_rooms():
    """(navigable [60, 80], explored [60, 80]): a west room (cols 1-38) the exploration saw, an east room
    (cols 42-78) walled off from it (no navigable path between them) and never seen."""
    nav = world((60, 80))
    nav[:, 39:42] = False
    explored = np.zeros_like(nav)
    explored[5:55, 5:30] = True
    return nav, explored


def test_start_poses_lie_on_navigable_cells_connected_to_the_explored_map():
    nav, explored = two_rooms()
    grid = grid_for(nav)
    poses = start_poses(nav, explored, grid, range(40), seed=0, scene_seed=7)
    lab, _ = ndimage.label(nav)
    west = lab[10, 10]
    for x, z, yaw in poses.values():
        r, c = grid.to_cell(x, z)
        assert nav[r, c] and lab[r, c] == west            # never in the unreachable east room
        assert 0.0 <= yaw < 360.0
        assert grid.to_world(r, c) == pytest.approx((x, z))   # a cell centre
    # not only the explored cells: the whole reachable room (unexplored part included) is drawn from
    assert any(not explored[grid.to_cell(x, z)] for x, z, _ in poses.values())


def test_start_poses_are_seeded_per_episode():
    nav, explored = two_rooms()
    grid = grid_for(nav)
    a = start_poses(nav, explored, grid, [0, 1, 2], seed=0, scene_seed=7)
    assert a == start_poses(nav, explored, grid, [0, 1, 2], seed=0, scene_seed=7)       # deterministic
    assert a[1] == start_poses(nav, explored, grid, [1], seed=0, scene_seed=7)[1]       # no other episode matters
    assert len({p for p in a.values()}) == 3                                              # they differ
    assert start_poses(nav, explored, grid, [0], seed=1, scene_seed=7)[0] != a[0]        # nav.start_seed
    assert start_poses(nav, explored, grid, [0], seed=0, scene_seed=8)[0] != a[0]        # the house
    with pytest.raises(UserError, match="explored map"):
        start_poses(nav, np.zeros_like(nav), grid, [0], seed=0, scene_seed=7)


def test_order_candidates():
    c = np.array([[3.0, 0.5, 0.0], [1.0, 9.0, 0.0], [0.0, 0.0, 2.0], [1.0, 0.0, 0.0]])
    assert np.array_equal(order_candidates(c, 0.0, 0.0, "rank", 0), c)
    near = order_candidates(c, 0.0, 0.0, "nearest", 0)
    assert near[:, 0].tolist() == [1.0, 1.0, 0.0, 3.0] and near[0, 1] == 9.0           # ties keep rank order
    assert order_candidates(c, 0.0, 0.0, "nearest", 1).tolist() == [[1.0, 9.0, 0.0]]
    assert order_candidates(c, 3.0, 0.0, "nearest", 1).tolist() == [[3.0, 0.5, 0.0]]
    assert order_candidates(np.zeros((0, 3)), 0.0, 0.0, "nearest", 1).shape == (0, 3)
    assert candidate_order("oracle_goal") == ("nearest", 1) and candidate_order("oracle_candidates") == ("nearest", 0)
    assert candidate_order("lagmemo") == candidate_order("vlmaps") == ("rank", 0)


def _queries(episodes=(0, 1), per=2):
    rows = [{"goal_id": f"e{e}_g{k}", "episode": e, "subtask": k, "modality": "object", "query": "chair",
             "image_index": -1, "scorable": True} for e in episodes for k in range(per)]
    return pd.DataFrame(rows)


def test_every_method_gets_the_same_start_poses():
    free = world((60, 60))
    sim = GridSim(free)
    q = _queries()
    starts = start_poses(free, np.ones_like(free), sim.grid, [0, 1], seed=0, scene_seed=3)
    assert starts[0] != starts[1]
    far = {g: np.array([[2.5, 0.4, 2.5], [0.5, 0.4, 0.5]]) for g in q["goal_id"]}
    runs = {m: run_method(m, False, q, far, {}, None, sim, empty_map(free.shape), starts, nav_cfg(max_steps=40),
                          None, 30.0, 8, order=o, keep=k).subtasks
            for m, (o, k) in {"a": ("rank", 0), "b": ("nearest", 1)}.items()}
    for m, sub in runs.items():
        for ep, g in sub.groupby("episode"):
            first = g.sort_values("subtask").iloc[0]
            assert (first["start_x"], first["start_z"], first["start_yaw"]) == pytest.approx(starts[ep])
            assert (g[["episode_start_x", "episode_start_z", "episode_start_yaw"]].to_numpy() == starts[ep]).all()
    cols = ["episode", "subtask", "episode_start_x", "episode_start_z", "episode_start_yaw"]
    assert runs["a"][cols].equals(runs["b"][cols])
    # the same poses although the methods differ (one candidate, nearest first, against both in rank order)
    assert runs["b"]["n_candidates"].eq(1).all() and runs["a"]["n_candidates"].eq(2).all()


def test_stop_within_the_budget_and_a_forced_stop_at_the_limit():
    """STOP issued: ``stopped`` and one ``stop`` action logged (no step); the budget spent: not stopped,
    outcome ``budget``, exactly ``max_steps`` actions and no ``stop`` logged."""
    free = world((60, 60))
    sim = GridSim(free)
    q = _queries(episodes=(0,), per=1)
    cands = {"e0_g0": np.array([[2.0, 0.4, 2.0]])}
    starts = {0: (*cell_xz(10, 10), 0.0)}
    out = {}
    for steps in (200, 4):
        r = run_method("m", False, q, cands, {}, None, sim, empty_map(free.shape), starts, nav_cfg(max_steps=steps),
                       None, 30.0, 8)
        out[steps] = (r.subtasks.iloc[0], r.steps)
    done, log = out[200]
    assert done["stopped"] and done["outcome"] == "first_candidate" and 4 < done["steps"] < 200
    assert log["action"].tolist()[-1] == "stop" and (log["action"] == "stop").sum() == 1
    assert log["step"].iloc[-1] == done["steps"]                            # STOP costs no step
    forced, log = out[4]
    assert not forced["stopped"] and forced["outcome"] == "budget" and forced["steps"] == 4
    assert len(log) == 4 and "stop" not in set(log["action"])


def test_the_ceilings_read_ground_truth_and_are_refused_by_the_checks():
    nav = nav_cfg()
    assert sorted(ground_truth_methods(nav.methods)) == ["oracle_candidates", "oracle_goal"]
    assert {m: reads_ground_truth(nav.methods[m]) for m in nav.compare} == \
        {m: m.startswith("oracle_") for m in nav.compare}
    assert not nav.methods["oracle_goal"].verify and nav.methods["oracle_candidates"].verify
    require_no_ground_truth(nav.methods, ["lagmemo", "vlmaps", "frontier", "lagmemo_noverify"], "test")
    for m in ("oracle_goal", "oracle_candidates"):
        with pytest.raises(UserError, match=m):
            require_no_ground_truth(nav.methods, ["lagmemo", m], "test")
    with pytest.raises(UserError, match="verify: false"):
        validate_nav(nav_cfg(**{"methods.oracle_goal.verify": True}))
    with pytest.raises(UserError, match="oracle_goal and oracle_candidates"):
        validate_nav(nav_cfg(**{"methods.lagmemo.candidates": "oracle"}))
