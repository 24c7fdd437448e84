"""Label-map helpers: hand-solvable cases and property tests."""

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from pipeline.errors import UserError
from pipeline.perception.masks import (border_fraction, erode, frame_rng, mask_stats, masks_table, mean_depth,
                                       pixel_features, relabel, table_features, touching_pairs)


def test_relabel_orders_by_area_and_drops_small():
    lab = np.array([[7, 7, 7, 3],
                    [7, 7, 3, 3],
                    [-1, 9, -1, -1]])
    out, sc = relabel(lab, min_area=2, scores={7: 0.5, 3: 0.9})
    assert out.dtype == np.int16
    np.testing.assert_array_equal(out, [[0, 0, 0, 1], [0, 0, 1, 1], [-1, -1, -1, -1]])
    np.testing.assert_allclose(sc, [0.5, 0.9])
    out2, _ = relabel(lab, max_masks=1)
    assert set(np.unique(out2)) == {-1, 0}


def test_mask_stats_hand_case():
    lab = np.full((4, 5), -1, np.int16)
    lab[1:3, 2:5] = 0
    lab[0, 0] = 1
    area, bbox = mask_stats(lab)
    np.testing.assert_array_equal(area, [6, 1])
    np.testing.assert_array_equal(bbox, [[2, 1, 5, 3], [0, 0, 1, 1]])


@settings(max_examples=30, deadline=None)
@given(arrays(np.int16, (5, 6), elements=st.integers(-1, 3)), st.integers(1, 4))
def test_pixel_features_matches_loop(lab, d):
    feats = np.random.default_rng(0).standard_normal((4, d)).astype(np.float32)
    out = pixel_features(lab, feats)
    assert out.shape == (5, 6, d) and out.dtype == np.float32
    for y in range(5):
        for x in range(6):
            want = feats[lab[y, x]] if lab[y, x] >= 0 else np.zeros(d)
            np.testing.assert_array_equal(out[y, x], want)


def test_pixel_features_rejects_missing_rows():
    with pytest.raises(UserError):
        pixel_features(np.array([[0, 2]]), np.zeros((2, 3)))


def test_border_fraction_square_touching_sides():
    lab = np.full((10, 10), -1)
    lab[0:4, 3:7] = 0          # touches the top: 4 border pixels / (4 * 4) = 0.25
    lab[6:10, 6:10] = 1        # touches bottom and right: 7 ring pixels / 16
    lab[4:6, 0:2] = -1
    f = border_fraction(lab, 2)
    np.testing.assert_allclose(f, [0.25, 7 / 16])


def test_mean_depth_ignores_invalid():
    lab = np.array([[0, 0, 1]])
    d = np.array([[2.0, 0.0, np.nan]])
    m = mean_depth(lab, d, 2)
    assert m[0] == 2.0 and np.isnan(m[1])


def test_touching_pairs_and_erode():
    lab = np.array([[0, 0, 1],
                    [0, 0, 1],
                    [2, 2, 2]])
    np.testing.assert_array_equal(touching_pairs(lab), [[0, 1], [0, 2], [1, 2]])
    big = np.zeros((5, 5), np.int16)
    e = erode(big, 1)               # the image border is not a boundary (edge padding)
    assert (e == 0).all()
    big[2, 2] = 1
    e = erode(big, 1)
    # 4-neighbourhood: the centre and its four neighbours go, the diagonal ones stay
    np.testing.assert_array_equal(e[1:4, 1:4], [[0, -1, 0], [-1, -1, -1], [0, -1, 0]])


def test_frame_rng_depends_on_content_and_seed():
    a = np.arange(12).reshape(3, 4)
    x1 = frame_rng(0, a).random(3)
    assert np.array_equal(x1, frame_rng(0, a.copy()).random(3))
    assert not np.array_equal(x1, frame_rng(1, a).random(3))
    b = a.copy(); b[0, 0] = 99
    assert not np.array_equal(x1, frame_rng(0, b).random(3))


def test_masks_table_schema_and_roundtrip(tmp_path):
    lab0 = np.array([[0, 0, -1], [1, -1, -1]], np.int16)
    lab1 = np.full((2, 3), -1, np.int16)
    f0 = np.array([[1, 0, 0], [0, 1, 0]], np.float32)
    t = masks_table([3, 5], [lab0, lab1], [np.array([0.9, 0.5]), np.zeros(0)], [f0, np.zeros((0, 3))], 3)
    assert t.schema.field("feature").type == pa.list_(pa.float16(), 3)
    assert t.schema.field("bbox").type == pa.list_(pa.int32(), 4)
    assert t.schema.field("mask_id").type == pa.int16()
    pq.write_table(t, tmp_path / "m.parquet")
    df = pd.read_parquet(tmp_path / "m.parquet")
    assert list(df["frame"]) == [3, 3] and list(df["area"]) == [2, 1]
    assert list(df["bbox"][0]) == [0, 0, 2, 1]
    np.testing.assert_array_equal(table_features(df), f0)
    np.testing.assert_array_equal(table_features(pq.read_table(tmp_path / "m.parquet")), f0)
