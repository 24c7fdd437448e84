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
