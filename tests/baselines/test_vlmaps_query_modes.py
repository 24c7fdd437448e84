"""VLMaps query modes `labels` (the original: argmax over goal + vocabulary) and `contrast` (peaks)."""

import numpy as np
import pytest

from pipeline.baselines.config import VLMapsQueryConfig
from pipeline.baselines.vlmaps import VLMapIndex
from pipeline.baselines.vlmaps.query import pick_peaks
from pipeline.errors import UserError


def unit(v):
    v = np.asarray(v, dtype=np.float32)
    return v / np.linalg.norm(v)


A, B, BG, C = unit([1, 0, 0, 0]), unit([0, 1, 0, 0]), unit([0, 0, 1, 0]), unit([0, 0, 0, 1])


def index(mode, vocab, extra_blob=None, **kw):
    """40 x 60 grid at 5 cm: background BG, blob A rows 8..12 x cols 8..12, blob B rows 27..33 x cols 42..48."""
    feat = np.tile(BG, (40, 60, 1))
    feat[8:13, 8:13] = A
    feat[27:34, 42:49] = B
    if extra_blob is not None:
        feat[5:10, 40:45] = extra_blob                   # centre cell (7, 42)
    cfg = VLMapsQueryConfig(mode=mode, **kw)
    return VLMapIndex(feat, np.ones((40, 60), np.float32), np.full((40, 60), 0.4, np.float32), (1.0, -2.0), 0.05,
                      cfg, None if vocab is None else np.stack(vocab))


def world(iz, ix):
    return [1.0 + ix * 0.05, -2.0 + iz * 0.05]


def test_labels_mode_returns_the_region_labelled_as_the_goal():
    idx = index("labels", [A, BG])                         # vocabulary: "table" (A) and "wall" (BG)
    xyz, scores = idx.query(B, top_k=5)
    # only blob B's cells have the goal as their argmax label: one region, centre cell (30, 45)
    assert len(xyz) == 1
    assert xyz[0][[0, 2]] == pytest.approx(world(30, 45), abs=1e-4) and xyz[0][1] == pytest.approx(0.4)
    assert scores[0] == pytest.approx(1.0, abs=1e-5)


def test_labels_mode_drops_the_vocabulary_word_that_names_the_goal():
    idx = index("labels", [A, BG])
    xyz, _ = idx.query(A, top_k=5)                         # "table" is in the vocabulary: it is the goal
    assert len(xyz) == 1 and xyz[0][[0, 2]] == pytest.approx(world(10, 10), abs=1e-4)


def test_labels_mode_ranks_regions_by_peak_goal_score():
    mixed = unit(B + 0.5 * BG)                             # cos(B) = 0.894 > cos(BG) = 0.447: labelled goal
    idx = index("labels", [A, BG], extra_blob=mixed)
    xyz, scores = idx.query(B, top_k=5)
    assert len(xyz) == 2 and scores[0] > scores[1]
    assert xyz[0][[0, 2]] == pytest.approx(world(30, 45), abs=1e-4)
    assert xyz[1][[0, 2]] == pytest.approx(world(7, 42), abs=1e-4)
    assert scores[1] == pytest.approx(float(mixed @ B), abs=1e-5)


def test_contrast_mode_peaks_are_spaced_and_best_first():
    idx = index("contrast", [A, BG])
    xyz, scores = idx.query(B, top_k=5)
    # the best peak lies on blob B (its smoothed contrast plateaus at 1 inside), the others >= 1 m away
    x0, z0 = world(27, 42)
    x1, z1 = world(33, 48)
    assert x0 <= xyz[0][0] <= x1 and z0 <= xyz[0][2] <= z1 and scores[0] == pytest.approx(1.0, abs=1e-6)
    assert (scores[1:] < 0).all()                          # elsewhere the vocabulary wins
    assert len(xyz) >= 3 and np.all(np.diff(scores) <= 1e-9)
    d = np.hypot(*(xyz[:, None, [0, 2]] - xyz[None, :, [0, 2]]).transpose(2, 0, 1))
    assert (d[np.triu_indices(len(xyz), 1)] > 1.0).all()


def test_pick_peaks_by_hand():
    s = np.array([[0.1, 0.9, 0.8, 0.2, 0.7]])
    assert pick_peaks(s, 1.5, 5) == [(0, 1), (0, 4)]
    assert pick_peaks(s, 0.5, 2) == [(0, 1), (0, 2)]
    s[0, 1] = np.nan                                       # unobserved cells are never peaks
    assert pick_peaks(s, 1.5, 5) == [(0, 2), (0, 4), (0, 0)]


def test_modes_need_a_vocabulary_and_a_known_name():
    with pytest.raises(UserError, match="vocabulary"):
        index("labels", None)
    with pytest.raises(UserError, match="mode"):
        index("nearest", None)
    with pytest.raises(UserError, match="dims"):
        index("contrast", [A[:3], BG[:3]])
    # the default rule needs no vocabulary
    xyz, _ = index("threshold", None).query(B, top_k=1)
    assert xyz[0][[0, 2]] == pytest.approx(world(30, 45), abs=1e-4)
