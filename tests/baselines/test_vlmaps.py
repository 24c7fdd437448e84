"""VLMaps baseline: fusion (running average, distance weighting, back-projection) and query."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from pipeline.baselines.config import BaselineConfig, VLMapsQueryConfig
from pipeline.baselines.vlmaps import FrameObs, GridAccumulator, VLMapIndex, build_grid, grid_extent
from pipeline.baselines.vlmaps.build import (cell_to_world, distance_weight, reference_running_average,
                                             world_to_cell)
from pipeline.baselines.vlmaps.query import smooth_heat
from pipeline.camera import Intrinsics, look_at, project
from pipeline.errors import UserError


def unit(v):
    v = np.asarray(v, dtype=np.float32)
    return v / np.linalg.norm(v)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 60), st.integers(0, 10_000))
def test_vectorised_running_average_matches_per_point_loop(n, seed):
    rng = np.random.default_rng(seed)
    n_cells, dim = 7, 4
    cell = rng.integers(0, n_cells, n)
    feat = rng.normal(size=(n, dim)).astype(np.float32)
    alpha = rng.uniform(0.05, 1.0, n)
    acc = GridAccumulator((1, n_cells), dim, (0.0, 0.0), 0.05, 0.0, 0.1)
    acc.add(cell, np.zeros(n), np.zeros((n, 3), np.uint8), feat, alpha)
    grid = acc.finish()
    ref_f, ref_w = reference_running_average(cell, feat, alpha, n_cells)
    np.testing.assert_allclose(grid.feature[0], ref_f, atol=1e-5)
    np.testing.assert_allclose(grid.weight[0], ref_w, rtol=1e-6)


def test_running_average_by_hand():
    acc = GridAccumulator((1, 2), 2, (0.0, 0.0), 0.05, 0.0, 0.1)
    # cell 0: (1,0) with weight 1 and (0,1) with weight 3 -> (0.25, 0.75); cell 1 untouched
    acc.add(np.array([0, 0]), np.zeros(2), np.zeros((2, 3), np.uint8), np.array([[1, 0], [0, 1]], np.float32),
            np.array([1.0, 3.0]))
    g = acc.finish()
    np.testing.assert_allclose(g.feature[0, 0], [0.25, 0.75], atol=1e-6)
    np.testing.assert_allclose(g.feature[0, 1], [0, 0])
    assert g.weight[0, 0] == pytest.approx(4.0) and g.weight[0, 1] == 0


def test_highest_point_sets_colour_height_and_obstacle():
    acc = GridAccumulator((1, 1), 1, (0.0, 0.0), 0.05, floor_y=0.0, obstacle_min_height_m=0.1)
    acc.add(np.array([0, 0]), np.array([0.0, 0.05]), np.array([[10, 10, 10], [20, 20, 20]], np.uint8), None, np.ones(2))
    g = acc.finish()
    assert g.height[0, 0] == pytest.approx(0.05) and tuple(g.rgb[0, 0]) == (20, 20, 20) and not g.obstacle[0, 0]
    acc.add(np.array([0]), np.array([0.5]), np.array([[30, 30, 30]], np.uint8), None, np.ones(1))
    g = acc.finish()
    assert g.height[0, 0] == pytest.approx(0.5) and tuple(g.rgb[0, 0]) == (30, 30, 30) and g.obstacle[0, 0]
    assert g.weight[0, 0] == 0  # no features were given


def test_distance_weight_values():
    assert distance_weight(np.array([0.0]), 0.6)[0] == pytest.approx(1.0)
    assert distance_weight(np.array([np.sqrt(1.2)]), 0.6)[0] == pytest.approx(np.exp(-1.0))
    assert distance_weight(np.array([3.0]), 0.6, enabled=False)[0] == 1.0


def test_cell_world_round_trip_and_extent():
    origin = (-1.0, 2.0)
    izx = np.array([[0, 0], [3, 5], [10, 2]])
    xz = cell_to_world(izx, origin, 0.05)
    np.testing.assert_array_equal(world_to_cell(xz + 0.02, origin, 0.05), izx)
    o, shape = grid_extent((0.0, 0.0), (10, 20), 0.1, 0.05)       # 2.0 m (x) by 1.0 m (z)
    assert shape == (20, 40) and o == pytest.approx((-0.025, -0.025))


def test_build_grid_downward_camera_assigns_mask_features():
    """A camera 1 m above a floor looking straight down; left / right image halves are masks 0 / 1."""
    intr = Intrinsics(80, 60, 40.0, 40.0, 39.5, 29.5)   # 2.5 cm per pixel on the floor
    c2w = look_at([0.0, 1.0, 0.0], [0.0, 0.0, 0.0])
    depth = np.ones((60, 80), np.float32)
    labels = np.zeros((60, 80), np.int16)
    labels[:, 40:] = 1
    e0, e1 = unit([1, 0, 0]), unit([0, 1, 0])
    cfg = BaselineConfig(cell_m=0.05, pixel_stride=1, height_min_m=-0.05, height_max_m=1.5)
    origin, shape = (-1.0, -1.0), (41, 41)
    fr = FrameObs(depth=depth, rgb=np.full((60, 80, 3), 100, np.uint8), labels=labels,
                  features=np.stack([e0, e1]), c2w=c2w)
    g = build_grid([fr], intr, cfg, origin, shape, floor_y=0.0, dim=3)
    wants = []
    for x, z in [(0.3, 0.1), (-0.3, -0.1)]:
        uv, _ = project(np.array([[x, 0.0, z]]), intr, c2w)
        u, v = uv[0]
        want = e0 if labels[int(round(v)), int(round(u))] == 0 else e1
        iz, ix = world_to_cell(np.array([[x, z]]), origin, 0.05)[0]
        assert g.weight[iz, ix] > 0
        np.testing.assert_allclose(g.feature[iz, ix], want, atol=1e-6)
        wants.append(tuple(want))
    assert wants[0] != wants[1]
    # the two halves are different world sides, and points are on the floor (height 0, no obstacle)
    assert np.nanmax(g.height) == pytest.approx(0.0, abs=1e-6) and not g.obstacle.any()
    # out of the height band -> nothing fused
    g2 = build_grid([fr], intr, cfg, origin, shape, floor_y=-2.0, dim=3)
    assert g2.weight.sum() == 0


def test_build_grid_rejects_empty_grid():
    with pytest.raises(UserError):
        build_grid([], Intrinsics(4, 4, 2, 2, 1.5, 1.5), BaselineConfig(), (0, 0), (0, 5), 0.0, 3)


THRESHOLD = VLMapsQueryConfig(mode="threshold")   # the tests below check the `threshold` rule (no vocabulary)


def two_blob_index(cfg=None):
    """Grid 40 x 60 at 5 cm: blob A (feature a) around cell (10, 10), blob B (feature b) around (30, 45)."""
    a, b, bg = unit([1, 0, 0]), unit([0, 1, 0]), unit([0, 0, 1])
    feat = np.tile(bg, (40, 60, 1))
    feat[8:13, 8:13] = a
    feat[27:34, 42:49] = b
    weight = np.ones((40, 60), np.float32)
    height = np.full((40, 60), 0.4, np.float32)
    cfg = cfg if cfg is not None else THRESHOLD
    return VLMapIndex(feat, weight, height, origin_xz=(1.0, -2.0), cell_m=0.05, cfg=cfg), a, b


def test_query_returns_the_right_blob_centre_first():
    idx, a, b = two_blob_index()
    xyz, scores = idx.query(b, top_k=5)
    # blob B spans rows 27..33, cols 42..48 -> centre cell (30, 45) -> world x = 1 + 45*0.05, z = -2 + 30*0.05
    assert xyz[0] == pytest.approx([1.0 + 45 * 0.05, 0.4, -2.0 + 30 * 0.05], abs=1e-4)
    assert scores[0] == pytest.approx(1.0, abs=1e-4)
    assert np.all(np.diff(scores) <= 0)
    xyz_a, _ = idx.query(a, top_k=5)
    assert xyz_a[0] == pytest.approx([1.0 + 10 * 0.05, 0.4, -2.0 + 10 * 0.05], abs=1e-4)


def test_query_widens_threshold_to_find_second_component():
    idx, a, b = two_blob_index()
    q = unit(a + 0.8 * b)                      # both blobs match, A better
    xyz, scores = idx.query(q, top_k=2)
    assert len(xyz) == 2 and scores[0] > scores[1]
    assert xyz[0][[0, 2]] == pytest.approx([1.5, -1.5], abs=1e-4)
    assert xyz[1][[0, 2]] == pytest.approx([3.25, -0.5], abs=1e-4)


def test_unobserved_cells_are_never_predicted():
    idx, a, b = two_blob_index()
    w = np.ones((40, 60), np.float32)
    w[27:34, 42:49] = 0                        # blob B never observed
    feat = np.zeros((40, 60, 3), np.float32)
    feat[:] = unit([0, 0, 1])
    feat[27:34, 42:49] = b
    idx2 = VLMapIndex(feat, w, np.zeros((40, 60), np.float32), (0.0, 0.0), 0.05, THRESHOLD)
    assert np.isnan(idx2.heat_map(b)[30, 45])
    xyz, scores = idx2.query(b, top_k=1)
    assert scores[0] < 0.5                     # only background remains


def test_smoothing_ignores_unobserved_cells():
    heat = np.ones((5, 5))
    obs = np.zeros((5, 5), bool)
    obs[1:4, 1:4] = True
    sm = smooth_heat(heat, obs, 1.0)
    np.testing.assert_allclose(sm[obs], 1.0)   # normalised convolution of a constant stays constant
    assert np.isnan(sm[0, 0])


def test_query_rejects_wrong_dim():
    idx, a, b = two_blob_index()
    with pytest.raises(UserError):
        idx.query(np.ones(5), top_k=5)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 6))
def test_query_properties_on_random_grids(seed, k):
    """Scores descend, at most k results, inside the grid, and rank 1 holds the smoothed map's peak."""
    rng = np.random.default_rng(seed)
    gz, gx, d = 20, 30, 5
    feat = rng.normal(size=(gz, gx, d)).astype(np.float32)
    weight = (rng.random((gz, gx)) > 0.2).astype(np.float32)
    cfg = VLMapsQueryConfig(mode="threshold", min_component_cells=1)
    idx = VLMapIndex(feat, weight, np.zeros((gz, gx), np.float32), (0.0, 0.0), 0.05, cfg)
    e = rng.normal(size=d).astype(np.float32)
    xyz, scores = idx.query(e, top_k=k)
    assert 1 <= len(xyz) <= k and np.all(np.diff(scores) <= 1e-7)
    assert np.all((xyz[:, 0] >= 0) & (xyz[:, 0] <= (gx - 1) * 0.05) & (xyz[:, 2] >= 0) & (xyz[:, 2] <= (gz - 1) * 0.05))
    sm = smooth_heat(idx.heat_map(e), idx.observed, cfg.smooth_sigma_cells)
    assert scores[0] == pytest.approx(np.nanmax(sm), abs=1e-6)


def test_build_grid_pair_aggregation_equals_per_pixel_reference():
    """build_grid sums weights per (cell, mask) first; it must equal the per-pixel running average."""
    from pipeline.baselines.vlmaps.build import frame_points

    rng = np.random.default_rng(3)
    intr = Intrinsics(32, 24, 20.0, 20.0, 15.5, 11.5)
    c2w = look_at([0.0, 1.2, 0.0], [0.4, 0.0, 0.9])
    depth = rng.uniform(0.5, 3.0, (24, 32)).astype(np.float32)
    depth[rng.random((24, 32)) < 0.1] = 0.0
    labels = rng.integers(-1, 4, (24, 32)).astype(np.int16)
    feats = rng.normal(size=(4, 6)).astype(np.float32)
    feats[2] = np.nan                                          # a label without a feature row
    cfg = BaselineConfig(pixel_stride=1, height_min_m=-10, height_max_m=10)
    origin, shape = (-3.0, -3.0), (120, 120)
    g = build_grid([FrameObs(depth, np.zeros((24, 32, 3), np.uint8), labels, feats, c2w)], intr, cfg, origin, shape, 0.0, 6)
    pts = frame_points(depth, np.zeros((24, 32, 3), np.uint8), labels, intr, c2w, cfg, origin, shape, 0.0)
    ok = (pts.label >= 0) & np.isfinite(feats[np.clip(pts.label, 0, 3)]).all(1)
    ref_f, ref_w = reference_running_average(pts.cell[ok], feats[pts.label[ok]], pts.alpha[ok], shape[0] * shape[1])
    assert ok.sum() > 100
    np.testing.assert_allclose(g.weight.reshape(-1), ref_w, rtol=1e-5)
    np.testing.assert_allclose(g.feature.reshape(-1, 6), ref_f, atol=1e-5)
