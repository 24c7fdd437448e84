"""Report tables, failure breakdown, localisation plumbing and figures on hand-made inputs."""

import numpy as np
import pandas as pd

from pipeline.eval.config import FailureConfig
from pipeline.eval.failures import entries_in_boxes, entry_ranks, failure_breakdown
from pipeline.eval.localize import encode_goals, goal_text, lagmemo_method_name, query_methods
from pipeline.eval.metrics import aggregate_scores, per_goal_scores
from pipeline.eval.plots import success_bars, topdown_predictions
from pipeline.eval.report import build_report, format_scores_table, markdown_table


def scores_df():
    rows = []
    for m, base in [("lagmemo", 0.7), ("vlmaps", 0.5)]:
        for i, mod in enumerate(["object", "text", "image", "average"]):
            rows.append({"method": m, "modality": mod, "n": 10 + i, "success": base + 0.05 * i, "mean_best_distance_m": 1.0 + i})
    return pd.DataFrame(rows)


def test_format_scores_table_lists_every_method_and_modality():
    txt = format_scores_table(scores_df())
    lines = txt.splitlines()
    assert all(c in lines[1] for c in ["object", "text", "image", "average"])
    lag = next(l for l in lines if l.startswith("lagmemo"))
    assert "70.0 (10)" in lag and "85.0 (13)" in lag
    assert any(l.startswith("vlmaps") and "50.0 (10)" in l for l in lines)


def test_markdown_table_values():
    md = markdown_table(scores_df()).splitlines()
    assert md[0] == "| Method | Object | Text | Image | Average |"
    assert md[2] == "| lagmemo | 70.0 | 75.0 | 80.0 | 85.0 |"
    assert markdown_table(scores_df(), "mean_best_distance_m").splitlines()[3] == "| vlmaps | 1.00 | 2.00 | 3.00 | 4.00 |"


def test_build_report_sections():
    fails = pd.DataFrame({"method": ["lagmemo"] * 3, "goal_id": ["a", "b", "c"], "modality": ["object", "text", "text"],
                          "reason": ["not_in_memory", "ranked_6_20", "ranked_6_20"],
                          "n_holding_entries": [0, 1, 2], "best_entry_rank": [-1, 9, 7], "best_distance_m": [3.0, 2, 4]})
    md = build_report("tiny", scores_df(), fails, {"n_goals": 13, "n_skipped": 2, "n_missed": 3, "pngs": ["x.png"]})
    for h in ["# Goal localisation", "## Top-5 success rate (%)", "## Mean distance", "## Failure breakdown", "![x.png](x.png)"]:
        assert h in md
    assert "| ranked_6_20 | 0 | 2 | 0 | 2 |" in md and "| ranked_beyond_20 | 0 | 0 | 0 | 0 |" in md and "skipped (not scorable): 2" in md


def test_entries_in_boxes_and_ranks():
    means = np.array([[0.1, 0.1, 0.1]] * 3 + [[0.2, 0.2, 0.2]] * 2 + [[5, 5, 5]] * 4, dtype=float)
    entry = np.array([0, 0, 0, 1, 1, 2, 2, 2, 2])
    got = entries_in_boxes(means, entry, np.array([[0, 0, 0]]), np.array([[1, 1, 1]]), min_gaussians=2)
    assert list(got) == [0, 1]
    assert list(entries_in_boxes(means, entry, np.array([[0, 0, 0]]), np.array([[1, 1, 1]]), 3)) == [0]
    feats = np.array([[1, 0], [0, 1], [1, 1]], dtype=float)
    assert list(entry_ranks(np.array([1.0, 0.1]), np.array([0, 1, 2]), feats)) == [1, 3, 2]


def test_failure_breakdown_reasons():
    goals = pd.DataFrame({"goal_id": ["g0", "g1", "g2"], "modality": ["object", "text", "image"],
                          "positions": [[[0.5, 0.5, 0.5]], [[10, 0, 10]], [[0.5, 0.5, 0.5]]],
                          "instance_ids": [[7], [8], [7]]})
    instances = pd.DataFrame({"instance_id": [7, 8], "box_min": [[0, 0, 0], [9.5, 0, 9.5]], "box_max": [[1, 1, 1], [10.5, 1, 10.5]]})
    means = np.array([[0.5, 0.5, 0.5]] * 5 + [[20, 0, 20]] * 5, float)
    entry = np.array([0] * 5 + [1] * 5)
    cb_entry = np.array([0, 1, 2, 3, 4, 5, 6])
    cb_feat = np.eye(7)
    # g0: entry 0 (the overlapping one) is the least similar of 7 -> rank 7; g2: entry 0 is the most similar
    emb = {"g0": np.array([0.01, 1, 0.9, 0.8, 0.7, 0.6, 0.5]), "g1": np.eye(7)[0], "g2": np.eye(7)[0]}
    misses = pd.DataFrame({"method": ["lagmemo"] * 3, "goal_id": ["g0", "g1", "g2"], "modality": ["object", "text", "image"],
                           "best_distance_m": [3.0, 4.0, 2.0]})
    f = failure_breakdown(misses, goals, instances, means, entry, cb_entry, cb_feat, emb, FailureConfig(min_gaussians=3), top_k=5)
    r = f.set_index("goal_id")
    assert r.loc["g0", "reason"] == "ranked_6_20" and r.loc["g0", "best_entry_rank"] == 7
    assert r.loc["g1", "reason"] == "not_in_memory"
    assert r.loc["g2", "reason"] == "mislocated" and r.loc["g2", "best_entry_rank"] == 1


def test_entry_holds_the_target_only_with_most_of_its_gaussians_inside():
    # entry 0: 3 of 4 inside (0.75), entry 1: 3 of 10 inside (0.3: a floor entry touching the box),
    # entry 2: 1 of 1 inside (share 1 but below min_gaussians)
    means = np.array([[0.5, 0.5, 0.5]] * 3 + [[9, 9, 9]] + [[0.6, 0.6, 0.6]] * 3 + [[20, 0, 20]] * 7 + [[0.4, 0.4, 0.4]], float)
    entry = np.array([0] * 4 + [1] * 10 + [2])
    lo, hi = np.array([[0, 0, 0]]), np.array([[1, 1, 1]])
    assert list(entries_in_boxes(means, entry, lo, hi, 3)) == [0, 1]                 # the old rule: any 3 inside
    assert list(entries_in_boxes(means, entry, lo, hi, 3, 0.5)) == [0]
    assert list(entries_in_boxes(means, entry, lo, hi, 1, 0.5)) == [0, 2]
    assert list(entries_in_boxes(means, entry, lo, hi, 3, 0.8)) == []
    # exactly half counts as holding
    assert list(entries_in_boxes(means[:4], np.array([0, 0, 1, 1]), lo, hi, 1, 0.5)) == [0, 1]


def test_failure_reasons_split_by_rank_and_absent_entries():
    # target box [0, 1]^3; entry 0 holds it (5 of 5 inside); entry 1 (5 of 5 inside a second target)
    # is not in the ranked codebook; 30 ranked rows: entry 0 plus 29 distractors
    goals = pd.DataFrame({"goal_id": ["near", "far", "top", "absent", "floor"], "modality": ["object"] * 5,
                          "positions": [[[0.5, 0.5, 0.5]]] * 3 + [[[5.5, 0.5, 5.5]], [[10.5, 0.5, 10.5]]],
                          "instance_ids": [[7], [7], [7], [8], [9]]})
    instances = pd.DataFrame({"instance_id": [7, 8, 9], "box_min": [[0, 0, 0], [5, 0, 5], [10, 0, 10]],
                              "box_max": [[1, 1, 1], [6, 1, 6], [11, 1, 11]]})
    # entry 2: a floor entry with 3 Gaussians in target 9's box and 20 elsewhere (share 0.13: does not hold it)
    means = np.array([[0.5, 0.5, 0.5]] * 5 + [[5.5, 0.5, 5.5]] * 5 + [[10.5, 0.5, 10.5]] * 3 + [[30, 0, 30]] * 20, float)
    entry = np.array([0] * 5 + [1] * 5 + [2] * 23)
    cb_entry = np.array([0, 2] + list(range(100, 128)))                   # entry 1 absent from the ranking
    D = 30
    cb_feat = np.eye(D)

    def emb_ranking_entry0_at(rank):
        e = np.linspace(1.0, 0.1, D)                                      # row r has cosine falling with r ...
        order = list(range(1, D))
        order.insert(rank - 1, 0)                                         # ... row 0 (entry 0) put at `rank`
        v = np.zeros(D)
        v[order] = e
        return v

    emb = {"near": emb_ranking_entry0_at(12), "far": emb_ranking_entry0_at(25), "top": emb_ranking_entry0_at(2),
           "absent": np.eye(D)[0], "floor": np.eye(D)[1]}
    misses = pd.DataFrame({"method": ["lagmemo"] * 5, "goal_id": list(emb), "modality": ["object"] * 5,
                           "best_distance_m": [3.0] * 5})
    cfg = FailureConfig(min_gaussians=3, hold_share=0.5, near_rank=20)
    r = failure_breakdown(misses, goals, instances, means, entry, cb_entry, cb_feat, emb, cfg, top_k=5).set_index("goal_id")
    assert (r.loc["near", "reason"], r.loc["near", "best_entry_rank"]) == ("ranked_6_20", 12)
    assert (r.loc["far", "reason"], r.loc["far", "best_entry_rank"]) == ("ranked_beyond_20", 25)
    assert (r.loc["top", "reason"], r.loc["top", "best_entry_rank"]) == ("mislocated", 2)
    assert r.loc["absent", "reason"] == "entry_absent" and r.loc["absent", "n_holding_entries"] == 1
    assert r.loc["floor", "reason"] == "not_in_memory"                   # 3 Gaussians inside, but 13 % of its entry
    loose = failure_breakdown(misses, goals, instances, means, entry, cb_entry, cb_feat, emb,
                              FailureConfig(min_gaussians=3, hold_share=0.0), top_k=5).set_index("goal_id")
    assert loose.loc["floor", "reason"] == "mislocated"                  # the old rule counted it as in memory


class FakeEncoder:
    dim = 3
    name = "fake"

    def encode_text(self, texts):
        table = {"chair": [1, 0, 0], "a red sofa near the window": [0, 1, 0]}
        return np.array([table[t] for t in texts], np.float32)

    reads_instance_buffer = True         # as the gt-fed sim_vlm ablation: gets the instance buffer, never depth

    def encode_image(self, rgb, instance=None, depth=None):
        assert instance is not None and depth is None
        return np.array([0, 0, 2.0], np.float32) if rgb.mean() > 100 else np.array([1.0, 0, 0], np.float32)


class FakeIndex:
    def query(self, e, top_k=5):
        k = int(np.argmax(e))
        return np.array([[k, 0, k], [k + 10, 0, k]] * 4, np.float32), np.linspace(1, 0, 8)


def test_encode_and_query_goals():
    goals = pd.DataFrame({"goal_id": ["o", "t", "i", "x"], "modality": ["object", "text", "image", "object"],
                          "query": ["chair", "a red sofa near the window", "", "chair"], "category": ["chair", "sofa", "lamp", "chair"],
                          "image_index": [-1, -1, 0, -1], "scorable": [True, True, True, False]})
    assert goal_text(goals.iloc[0]) == "chair" and goal_text(goals.iloc[1]) == "a red sofa near the window"
    imgs = {"rgb": np.full((1, 4, 4, 3), 200, np.uint8), "instance": np.zeros((1, 4, 4), np.int32), "depth": np.ones((1, 4, 4), np.float16)}
    enc = encode_goals(goals, imgs, FakeEncoder())
    assert enc.skipped == 1 and enc.goal_ids == ["o", "t", "i"]
    np.testing.assert_allclose(enc.embedding[2], [0, 0, 1])          # normalised
    pred, q = query_methods({"m1": FakeIndex(), "m2": FakeIndex()}, enc, top_k=5)
    assert len(pred) == 2 * 3 * 5 and pred["rank"].max() == 5 and pred["rank"].min() == 1
    assert set(q.columns) >= {"goal_id", "method", "encode_ms", "lookup_ms"} and len(q) == 6
    p = pred[(pred.method == "m1") & (pred.goal_id == "t") & (pred["rank"] == 1)].iloc[0]
    assert (p.x, p.z) == (1, 1)


def test_lagmemo_method_names():
    assert lagmemo_method_name({"quantizer": "codebook", "keyframes": True}) == "lagmemo"
    assert lagmemo_method_name({"quantizer": "codebook", "keyframes": False}) == "lagmemo-no-keyframes"
    assert lagmemo_method_name({"quantizer": "autoencoder", "keyframes": True}) == "lagmemo-autoencoder"
    assert lagmemo_method_name({"quantizer": "autoencoder", "keyframes": False}) == "lagmemo-no-keyframes-autoencoder"
    assert lagmemo_method_name({"quantizer": "codebook", "keyframes": True, "label": "paper-codebook"}) == "lagmemo-paper-codebook"
    assert lagmemo_method_name({"quantizer": "codebook", "label": ""}) == "lagmemo"


def test_figures_are_written(tmp_path):
    goals = pd.DataFrame({"goal_id": ["o", "t", "i"], "modality": ["object", "text", "image"], "query": ["a", "b", "c"],
                          "positions": [[[1, 0, 1]], [[2, 0, 2]], [[3, 0, 1]]], "scorable": [True] * 3})
    pred = pd.DataFrame({"method": ["lagmemo", "vlmaps"] * 3, "goal_id": ["o", "o", "t", "t", "i", "i"], "rank": [1] * 6,
                         "x": np.arange(6.0) / 2, "y": 0.0, "z": 1.0, "score": 1.0})
    house = np.zeros((40, 80), np.uint8)
    house[5:35, 5:75] = 1
    p1 = topdown_predictions(tmp_path / "top.png", house, (0.0, 0.0), 0.05, np.array([[0.5, 0.5], [2, 1]]), goals, pred,
                             rooms=[{"name": "kitchen", "rect_xz": [0.2, 0.2, 2.0, 1.8]}])
    pg = per_goal_scores(pred, goals, 1.5)
    p2 = success_bars(tmp_path / "bars.png", aggregate_scores(pg))
    for p in (p1, p2):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000
