"""Scoring on hand-made goals and predictions whose success is known."""

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings, strategies as st

from pipeline.errors import UserError
from pipeline.eval.metrics import aggregate_scores, ground_plane_distance, per_goal_scores, score_goal


def test_radius_boundary_on_ground_plane():
    gt = np.array([[0.0, 0.0, 0.0]])
    assert score_goal(np.array([[1.49, 0.0, 0.0]]), gt, 1.5)[0]
    assert not score_goal(np.array([[1.51, 0.0, 0.0]]), gt, 1.5)[0]
    # diagonal on the ground plane: (1.05, 1.05) -> 1.485 m succeeds
    assert score_goal(np.array([[1.05, 0.0, 1.05]]), gt, 1.5)[0]


def test_height_is_ignored():
    gt = np.array([[2.0, 0.3, -1.0]])
    ok, d, _ = score_goal(np.array([[2.0 + 1.49, 5.0, -1.0]]), gt, 1.5)
    assert ok and d == pytest.approx(1.49)
    assert ground_plane_distance(np.array([[0, 100.0, 0]]), np.array([[0, -100.0, 0]]))[0] == 0


def test_nearest_of_several_instances_counts():
    gt = np.array([[0.0, 0, 0], [10.0, 0, 0]])
    ok, d, _ = score_goal(np.array([[8.6, 0, 0]]), gt, 1.5)
    assert ok and d == pytest.approx(1.4)


def test_top5_not_top1_and_sixth_ignored():
    gt = np.array([[0.0, 0, 0]])
    far = [[5.0 + i, 0, 0] for i in range(4)]
    pred = np.array(far + [[1.0, 0, 0]])                       # correct at rank 5
    ok, d, rank = score_goal(pred, gt, 1.5, top_k=5)
    assert ok and rank == 5 and d == pytest.approx(1.0)
    pred6 = np.array(far + [[6.0, 0, 0], [0.0, 0, 0]])         # correct only at rank 6
    assert not score_goal(pred6, gt, 1.5, top_k=5)[0]
    assert not score_goal(pred, gt, 1.5, top_k=1)[0]


def test_no_prediction_fails_and_no_gt_is_user_error():
    ok, d, rank = score_goal(np.zeros((0, 3)), np.array([[0.0, 0, 0]]), 1.5)
    assert not ok and d == np.inf and rank == 0
    with pytest.raises(UserError):
        score_goal(np.zeros((1, 3)), np.zeros((0, 3)), 1.5)


@settings(max_examples=50, deadline=None)
@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(-3, 3), st.floats(0, 2 * np.pi), st.floats(0, 3))
def test_success_iff_ground_distance_within_radius(gx, gz, dy, ang, r):
    gt = np.array([[gx, 0.0, gz]])
    pred = np.array([[gx + r * np.cos(ang), dy, gz + r * np.sin(ang)]])
    ok, d, _ = score_goal(pred, gt, 1.5)
    assert d == pytest.approx(r, abs=1e-9)
    if abs(r - 1.5) > 1e-9:
        assert ok == (r <= 1.5)


def make_tables():
    goals = pd.DataFrame({
        "goal_id": ["o1", "o2", "t1", "i1", "skip"],
        "modality": ["object", "object", "text", "image", "object"],
        "positions": [[[0, 0, 0]], [[5, 0, 5], [9, 0, 9]], [[2, 0, 2]], [[-3, 0, 1]], [[0, 0, 0]]],
        "scorable": [True, True, True, True, False],
    })
    rows = [
        ("a", "o1", 1, 1.0, 0.0, 0.0), ("a", "o2", 1, 9.0, 1.0, 10.0), ("a", "t1", 1, 2.0, 0.0, 2.0),
        ("a", "i1", 1, 10.0, 0.0, 10.0), ("a", "i1", 2, 11.0, 0.0, 11.0),
        ("b", "o1", 1, 3.0, 0.0, 0.0), ("b", "t1", 1, 2.0, 0.0, 3.0),
    ]
    pred = pd.DataFrame(rows, columns=["method", "goal_id", "rank", "x", "y", "z"])
    pred["score"] = 1.0
    return goals, pred


def test_per_goal_and_aggregate():
    goals, pred = make_tables()
    pg = per_goal_scores(pred, goals, 1.5, methods=["a", "b"])
    assert len(pg) == 8                                          # 4 scorable goals x 2 methods, 'skip' skipped
    a = pg[pg["method"] == "a"].set_index("goal_id")
    assert a.loc["o1", "success"] and a.loc["o2", "success"] and a.loc["t1", "success"] and not a.loc["i1", "success"]
    assert a.loc["o2", "best_distance_m"] == pytest.approx(1.0)  # nearest of the two instances, height ignored
    b = pg[pg["method"] == "b"].set_index("goal_id")
    assert not b.loc["o2", "success"] and b.loc["o2", "best_distance_m"] == np.inf   # no prediction -> failure
    s = aggregate_scores(pg, ["a", "b"]).set_index(["method", "modality"])
    assert s.loc[("a", "object"), "success"] == 1.0 and s.loc[("a", "object"), "n"] == 2
    assert s.loc[("a", "image"), "success"] == 0.0
    assert s.loc[("a", "average"), "success"] == pytest.approx(0.75) and s.loc[("a", "average"), "n"] == 4
    assert s.loc[("b", "average"), "success"] == pytest.approx(1 / 4)   # only t1 (1 m away)
    # mean best distance ignores goals without predictions: b has o1 (3 m), t1 (1 m), i1 none, o2 none
    assert s.loc[("b", "average"), "mean_best_distance_m"] == pytest.approx(2.0)
    assert set(s.reset_index()["modality"]) == {"object", "text", "image", "average"}
    # what each returns: a gives 1, 1, 1, 2 predictions (o1, o2, t1, i1), b 1, 0, 1, 0; all fewer than 5
    assert s.loc[("a", "average"), "mean_predictions"] == pytest.approx(5 / 4)
    assert s.loc[("b", "object"), "mean_predictions"] == pytest.approx(0.5)
    assert s.loc[("a", "image"), "share_fewer"] == 1.0
    s2 = aggregate_scores(pg, ["a", "b"], top_k=2).set_index(["method", "modality"])
    assert s2.loc[("a", "image"), "share_fewer"] == 0.0 and s2.loc[("a", "average"), "share_fewer"] == pytest.approx(0.75)
    from pipeline.eval.report import returned_table
    assert "| a | 1.00 / 100.0 | 1.00 / 100.0 | 2.00 / 100.0 | 1.25 / 100.0 |" in returned_table(s.reset_index())
