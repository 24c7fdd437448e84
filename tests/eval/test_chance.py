"""Chance baselines on hand-made navigable maps."""

import numpy as np
import pandas as pd
import pytest

from pipeline.eval.chance import chance_per_goal, coverage_layout, layout_success, navigable_xz, random_points_success


def test_navigable_cells_to_world():
    nav = np.zeros((3, 4), bool)
    nav[2, 1] = True                      # row = z, column = x
    np.testing.assert_allclose(navigable_xz(nav, (10.0, -1.0), 0.5), [[10.5, 0.0]])


def test_random_points_exact_probability():
    # 100 cells on a line x = 0..99 m; a goal at x = 0 with radius 1.5 covers cells 0 and 1: p = 0.02
    cells = np.stack([np.arange(100.0), np.zeros(100)], 1)
    p = random_points_success(cells, np.array([[0.0, 5.0, 0.0]]), 1.5, k=5)
    assert p == pytest.approx(1 - 0.98 ** 5)
    assert random_points_success(cells, np.array([[500.0, 0, 0]]), 1.5, k=5) == 0.0
    assert random_points_success(cells, np.array([[0.0, 0, 0]]), 1000.0, k=1) == 1.0


def test_layout_covers_separate_blobs_and_ignores_goals():
    # two 11 x 11 blobs of cells around x = 0 and x = 20: a 2-point layout sits at their centres
    g = np.stack(np.meshgrid(np.linspace(-1, 1, 11), np.linspace(-1, 1, 11)), -1).reshape(-1, 2)
    cells = np.concatenate([g, g + [20.0, 0.0]])
    lay = coverage_layout(cells, 2)
    np.testing.assert_allclose(sorted(lay[:, 0]), [0.0, 20.0], atol=1e-9)
    np.testing.assert_allclose(lay[:, 1], 0.0, atol=1e-9)
    assert layout_success(lay, np.array([[19.0, 0, 0.5]]), 1.5)
    assert not layout_success(lay, np.array([[10.0, 0, 0]]), 1.5)
    assert coverage_layout(cells[:1], 5).shape == (1, 2)


def test_chance_rows_per_scorable_goal():
    nav = np.ones((20, 20), bool)
    goals = pd.DataFrame({"goal_id": ["a", "b"], "modality": ["object", "text"], "scorable": [True, False],
                          "positions": [[[0.5, 0.0, 0.5]], [[0.0, 0.0, 0.0]]]})
    rows = chance_per_goal(goals, nav, (0.0, 0.0), 0.05, 1.5, 5)
    assert [(r["method"], r["goal_id"]) for r in rows] == [("chance-random", "a"), ("chance-layout", "a")]
    assert rows[0]["success"] == 1.0 and rows[1]["success"] == 1.0   # the map is 1 m wide: always within 1.5 m


def test_room_type_named():
    from pipeline.eval.chance import room_type_named

    assert room_type_named("find the crimson cup, located in the living room 2") == "living room"
    assert room_type_named("go to the sofa within the Laundry Room") == "laundry room"
    assert room_type_named("the kitchen has a little bowl") == "kitchen"
    assert room_type_named("sofa") == "" and room_type_named("the bedroomy thing") == ""


def test_room_prior_restricts_points_to_the_named_rooms():
    from pipeline.eval.chance import cells_in_rooms

    # 20 x 10 cells of 1 m; kitchen = x in [0, 4.5], the rest a bedroom; goal at x = 1, z = 5
    nav = np.ones((10, 20), bool)
    rooms = [{"type": "kitchen", "rect_xz": [0.0, 0.0, 4.5, 9.5]}, {"type": "bedroom", "rect_xz": [4.5, 0.0, 19.5, 9.5]}]
    cells = navigable_xz(nav, (0.0, 0.0), 1.0)
    assert len(cells_in_rooms(cells, rooms, "kitchen")) == 50 and len(cells_in_rooms(cells, rooms, "office")) == 0
    goals = pd.DataFrame({"goal_id": ["t", "o", "i"], "modality": ["text", "object", "image"],
                          "query": ["the crimson cup, located in the kitchen", "cup", "kitchen"],
                          "positions": [[[1.0, 0.0, 5.0]]] * 3, "scorable": [True] * 3})
    rows = pd.DataFrame(chance_per_goal(goals, nav, (0.0, 0.0), 1.0, 1.5, 5, rooms=rooms))
    r = rows.set_index(["method", "goal_id"])["success"]
    # cells within 1.5 m of (1, 5): x in 0..2, z in 4..6 plus (1, 3), (1, 7), (3, 5)... count them exactly
    xz = navigable_xz(nav, (0.0, 0.0), 1.0)
    near = ((xz - [1.0, 5.0]) ** 2).sum(1) <= 1.5 ** 2
    p_all, p_kitchen = near.sum() / len(xz), near.sum() / 50               # every near cell lies in the kitchen
    assert r[("room-prior", "t")] == pytest.approx(1 - (1 - p_kitchen) ** 5)
    assert r[("room-prior", "o")] == pytest.approx(1 - (1 - p_all) ** 5) == r[("chance-random", "o")]
    assert r[("room-prior", "i")] == r[("chance-random", "i")]           # image labels are not read
    assert r[("room-prior", "t")] > r[("chance-random", "t")]
    assert "room-prior" not in set(pd.DataFrame(chance_per_goal(goals, nav, (0.0, 0.0), 1.0, 1.5, 5))["method"])


def test_room_prior_is_flagged_as_reading_ground_truth_and_is_not_a_chance_row():
    from pipeline.eval.chance import BASELINE_METHODS, CHANCE_METHODS, READS_GROUND_TRUTH, label

    assert "room-prior" in READS_GROUND_TRUTH and "room-prior" not in CHANCE_METHODS
    assert set(CHANCE_METHODS) == {"chance-random", "chance-layout"} and not set(CHANCE_METHODS) & set(READS_GROUND_TRUTH)
    assert "room-prior" in BASELINE_METHODS
    assert label("room-prior") == "room prior (reads the floor plan) [reads ground truth]"
    assert label("chance-random") == "chance-random"
