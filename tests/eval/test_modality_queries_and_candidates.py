"""Per-modality query settings (``localize.by_modality``) and navigation's candidate lists (``candidates.parquet``).

Hand-made maps: a memory of entries whose places are known, a VLMaps grid of five objects 1.5 m apart.
"""

import numpy as np
import pandas as pd
import pytest

from pipeline.baselines.config import VLMapsQueryConfig
from pipeline.baselines.vlmaps import VLMapIndex
from pipeline.errors import UserError
from pipeline.eval.config import modality_query, validate_localize
from pipeline.eval.localize import EncodedGoals, PerModality, candidate_list, query_candidates, query_methods
from pipeline.memory.query import MemoryIndex
from pipeline.runner import compose


def unit(v):
    v = np.asarray(v, dtype=np.float32)
    return v / np.linalg.norm(v)


def ground_gaps(xyz):
    g = np.asarray(xyz)[:, [0, 2]]
    d = np.linalg.norm(g[:, None] - g[None], axis=-1)
    return d[np.triu_indices(len(g), 1)]


# --- per-modality settings ---------------------------------------------------------------------------

def test_modality_query_merges_the_modality_keys_over_the_base():
    cfg = compose(["++localize.by_modality.text.vlmaps.mode=threshold", "++localize.by_modality.text.vlmaps.threshold_margin=0.1",
                   "++localize.by_modality.image.lagmemo.nms_radius=0.0", "localize.vlmaps.closing_iters=1"]).localize
    validate_localize(cfg)
    t, o, i = (modality_query(cfg, "vlmaps", m) for m in ("text", "object", "image"))
    assert (t.mode, t.threshold_margin, t.closing_iters) == ("threshold", 0.1, 1)     # base keys still apply
    assert (o.mode, o.threshold_margin, o.closing_iters) == ("labels", 0.05, 0)       # the shipped object key wins
    assert (i.mode, i.threshold_margin, i.closing_iters) == ("threshold", 0.10, 1)
    assert modality_query(cfg, "lagmemo", "image").nms_radius == 0.0
    assert modality_query(cfg, "lagmemo", "object").nms_radius == modality_query(cfg, "lagmemo", "text").nms_radius == 1.0


def test_the_shipped_per_modality_settings_are_the_published_study_choices():
    """Each method's published per-modality choice (benchmarks/results/tune_<method>.json), applied as its
    study configuration's localize overrides, is what a goal of that modality is queried with by default."""
    import json

    import yaml

    from pipeline.config import resolve_path

    cfg = compose([]).localize
    for method in ("vlmaps", "lagmemo"):
        res = json.loads(resolve_path(f"benchmarks/results/tune_{method}.json").read_text())
        overrides = {r["name"]: r["overrides"] for r in res["results"]}
        for modality, choice in res["selected_per_modality"].items():
            q = modality_query(cfg, method, modality)
            for o in overrides[choice["name"]]:
                key, value = o.split("=", 1)
                if key.startswith(f"localize.{method}."):
                    assert getattr(q, key.rsplit(".", 1)[1]) == yaml.safe_load(value), (method, modality, o)


def test_unknown_or_bad_modality_keys_are_user_errors():
    with pytest.raises(UserError, match="by_modality.text.vlmaps: unknown keys"):
        validate_localize(compose(["++localize.by_modality.text.vlmaps.nms_radius=1.0"]).localize)
    with pytest.raises(UserError, match="mode"):
        validate_localize(compose(["++localize.by_modality.object.vlmaps.mode=heat"]).localize)
    with pytest.raises(UserError, match="by_modality.image.lagmemo"):
        validate_localize(compose(["++localize.by_modality.image.lagmemo.location=median"]).localize)


class Fixed:
    """An index that answers every query with one fixed place."""

    def __init__(self, x):
        self.x = float(x)

    def query(self, embedding, top_k=5):
        return np.array([[self.x, 0.0, 0.0]], np.float32), np.array([1.0], np.float32)


def test_each_goal_takes_its_modality_index():
    enc = EncodedGoals(["o", "t", "i"], ["object", "text", "image"], np.eye(3, dtype=np.float32), np.zeros(3), 0)
    per = PerModality({"object": Fixed(1), "text": Fixed(2), "image": Fixed(3)}, {})
    pred, q = query_methods({"m": per}, enc, top_k=5)
    assert dict(zip(pred["goal_id"], pred["x"])) == {"o": 1.0, "t": 2.0, "i": 3.0}
    cand = query_candidates({"m": per}, enc, n=5, spacing_m=1.0)
    assert dict(zip(cand["goal_id"], cand["x"])) == {"o": 1.0, "t": 2.0, "i": 3.0}   # fallback: top-n, spaced
    pred2, _ = query_methods({"m": Fixed(7)}, enc, top_k=5)                          # a plain index still works
    assert set(pred2["x"]) == {7.0}


# --- candidate lists ----------------------------------------------------------------------------------

PLACES = np.array([[0, 0], [1.5, 0], [3, 0], [0, 1.5], [1.5, 1.5]], float)   # five objects, 1.5 m apart


def memory_index(places, twins=True):
    """One entry per place with score falling by place; twins (0.3 m off, scoring between) when ``twins``."""
    locs, feats = [], []
    goal = unit([1, 0, 0])
    for i, (x, z) in enumerate(places):
        for dz, w in ((0.0, 0.0),) + (((0.3, 0.05),) if twins else ()):
            locs.append([x, 0.5, z + dz])
            c = 0.95 - 0.1 * i - w                                          # cosine with the goal
            feats.append(unit([c, np.sqrt(1 - c * c), 0]))
    return MemoryIndex(np.stack(feats), np.array(locs, np.float32)), goal


def test_lagmemo_candidates_are_five_distinct_places_in_score_order():
    idx, goal = memory_index(PLACES)
    xyz, s = idx.candidates(goal, n=5, spacing_m=1.0)
    assert len(xyz) == 5 and ground_gaps(xyz).min() >= 1.0
    assert np.all(np.diff(s) <= 0)
    np.testing.assert_allclose(np.sort(xyz[:, [0, 2]], axis=0), np.sort(PLACES, axis=0), atol=1e-6)
    # the query's top-5 with 1 m NMS (radius 0: the twins take slots) is another list
    q, _ = MemoryIndex(idx.features, idx.locations, 0.0).query(goal, top_k=5)
    assert ground_gaps(q).min() < 1.0


def test_lagmemo_candidates_fewer_only_when_the_memory_holds_fewer_places():
    idx, goal = memory_index(PLACES[:3])
    xyz, s = idx.candidates(goal, n=5, spacing_m=1.0)
    assert len(xyz) == 3 and ground_gaps(xyz).min() >= 1.0        # six entries, three places: never a twin
    xyz, _ = idx.candidates(goal, n=8, spacing_m=0.2)
    assert len(xyz) == 6                                          # at 0.2 m the twins are places of their own


A, B, BG = unit([1, 0, 0, 0]), unit([0, 1, 0, 0]), unit([0, 0, 1, 0])
CELL = 0.05


def grid_index(mode, n_objects=5, size=(80, 100), weak=None):
    """A grid at 5 cm: background BG, object i a 5 x 5 cell blob of features between A (i = 0) and B, so the
    goal A scores highest on object 0 and less on each later one; observed everywhere."""
    feat = np.tile(BG, size + (1,))
    for i, (x, z) in enumerate(PLACES[:n_objects]):
        iz, ix = int(round((z + 0.5) / CELL)), int(round((x + 0.5) / CELL))
        t = 0.15 * i if weak is None else weak[i]
        feat[iz - 2:iz + 3, ix - 2:ix + 3] = unit(A * (1 - t) + B * t + 0.3 * BG)
    cfg = VLMapsQueryConfig(mode=mode, vocabulary=["b", "wall"], min_component_cells=1)
    return VLMapIndex(feat, np.ones(size, np.float32), np.full(size, 0.4, np.float32), (-0.5, -0.5), CELL, cfg,
                      np.stack([B, BG]))


@pytest.mark.parametrize("mode", ["labels", "threshold", "contrast"])
def test_vlmaps_candidates_spaced_in_score_order_and_start_with_the_query(mode):
    idx = grid_index(mode)
    q, qs = idx.query(A, top_k=5)
    xyz, s = idx.candidates(A, n=5, spacing_m=1.0)
    assert len(xyz) == 5 and ground_gaps(xyz).min() >= 1.0 - 1e-6
    assert np.all(np.diff(s) <= 1e-6)
    np.testing.assert_allclose(xyz[0], q[0], atol=1e-6)             # the query's best place comes first
    assert np.hypot(xyz[0, 0] - PLACES[0, 0], xyz[0, 2] - PLACES[0, 1]) < 0.1


def test_vlmaps_labels_candidates_go_past_the_labelled_components():
    """Goal A: only object 0 is labelled A (the others are nearer B), so labels' top-5 has one place; the candidate
    list continues with heat-map peaks, the other objects among them, 1 m apart."""
    idx = grid_index("labels", weak=[0.0, 0.55, 0.6, 0.65, 0.7])
    q, _ = idx.query(A, top_k=5)
    assert len(q) == 1
    xyz, s = idx.candidates(A, n=5, spacing_m=1.0)
    assert len(xyz) == 5 and ground_gaps(xyz).min() >= 1.0 - 1e-6 and np.all(np.diff(s) <= 1e-6)
    hit = [np.min(np.hypot(xyz[:, 0] - x, xyz[:, 2] - z)) < 0.2 for x, z in PLACES]
    assert sum(hit) >= 4


def test_vlmaps_candidates_fewer_only_when_the_map_holds_fewer_places():
    idx = grid_index("threshold", n_objects=1, size=(20, 20))     # 1 x 1 m observed: one place 1 m apart at most ...
    xyz, _ = idx.candidates(A, n=5, spacing_m=1.0)
    assert 1 <= len(xyz) <= 2 and (len(xyz) == 1 or ground_gaps(xyz).min() >= 1.0 - 1e-6)
    xyz, _ = idx.candidates(A, n=5, spacing_m=0.3)                # ... more at a finer spacing
    assert len(xyz) == 5 and ground_gaps(xyz).min() >= 0.3 - 1e-6


def test_candidate_list_of_an_index_without_its_own_walk():
    class Top:
        def query(self, embedding, top_k=5):
            xyz = np.array([[0, 0, 0], [0.5, 0, 0], [2, 0, 0], [4, 0, 0]], np.float32)[:top_k]
            return xyz, np.array([0.9, 0.8, 0.7, 0.6], np.float32)[:top_k]

    xyz, s = candidate_list(Top(), np.ones(3), n=5, spacing_m=1.0)
    assert xyz[:, 0].tolist() == [0.0, 2.0, 4.0] and np.allclose(s, [0.9, 0.7, 0.6])
