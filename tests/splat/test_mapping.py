"""SplaTAM-style mapper: densification, optimisation, keyframe sampling, pruning, bad input.

Scenes are analytic (a textured wall seen from a few posed cameras), so the observed
colour and depth are exact and independent of the rasteriser under test.
"""

from dataclasses import replace

import numpy as np
import pytest
import torch

from pipeline.camera import Intrinsics, backproject, look_at, pixel_rays, project
from pipeline.errors import StageFailed, UserError
from pipeline.splat import RenderOutput
from pipeline.splat.config import ReconConfig
from pipeline.splat.gaussians import Gaussians
from pipeline.splat.mapping import (Mapper, downsample_depth, keyframe_probabilities, mapped_positions,
                                    prepare_frames, reconstruct, scene_radius)


# ------------------------------------------------------------------ synthetic scene
def texture(x, y):
    """Smooth colour field plus a 0.5 m checker on the wall plane, values in 0..1 [..., 3]."""
    r = 0.5 + 0.4 * np.sin(3.0 * x)
    g = 0.5 + 0.4 * np.cos(2.0 * y + 0.5)
    b = np.where((np.floor(2 * x) + np.floor(2 * y)) % 2 == 0, 0.8, 0.2)
    return np.stack([r, g, b], -1)


def wall_scene(n=4, W=32, H=24, hfov=45.0, wall_z=-3.0):
    """``n`` RDF cameras at y = 1 m sliding along x and panning, looking at the wall z = wall_z (world)."""
    intr = Intrinsics.from_hfov(W, H, hfov)
    c2ws, rgbs, depths = [], [], []
    for k in range(n):
        eye = np.array([0.3 * k - 0.45, 1.0, 0.0])
        c2w = look_at(eye, eye + np.array([0.1 * (k - 1.5), 0.0, -1.0]))
        rays = pixel_rays(intr) @ c2w[:3, :3].T      # world directions with z_cam = 1
        t = (wall_z - eye[2]) / rays[..., 2]          # = z-depth, since z_cam of the ray is 1
        pts = eye + rays * t[..., None]
        rgbs.append((texture(pts[..., 0], pts[..., 1]) * 255 + 0.5).astype(np.uint8))
        depths.append(t.astype(np.float16))
        c2ws.append(c2w)
    return np.stack(rgbs), np.stack(depths), np.stack(c2ws), intr


def cfg_fast(**kw):
    base = ReconConfig(backend="numba", device="cpu", frame_stride=1, iters_current=4, iters_keyframes=4,
                       n_comparisons=2, psnr_refresh_every=5, densify_pixel_stride=1)
    return replace(base, **kw)


class FakeRender:
    """A render function returning prescribed images (and counting calls per camera)."""

    def __init__(self, color, depth, alpha):
        self.color, self.depth, self.alpha = color, depth, alpha
        self.calls = []

    def __call__(self, means, rgb, radius, opacity, camera, features=None, backend="auto"):
        self.calls.append(camera)
        # keep the graph connected to the parameters so that backward works
        tie = 0.0 * (means.sum() + rgb.sum() + radius.sum() + opacity.sum())
        return RenderOutput(self.color + tie, self.depth + tie, self.alpha + tie)


# ------------------------------------------------------------------ densification
def test_densify_adds_exactly_where_the_silhouette_is_empty():
    rgb, depth, c2w, intr = wall_scene(n=1)
    depth[0, :3, :5] = 0  # a patch without valid depth never gets Gaussians
    cfg = cfg_fast()
    frames = prepare_frames(rgb, depth, c2w, intr, cfg)
    H, W = intr.height, intr.width
    obs_depth = torch.as_tensor(frames.depth[0])
    alpha = torch.zeros(H, W)
    alpha[:, : W // 2] = 1.0          # left half covered, right half empty
    alpha[5, 20] = 0.6                # covered enough (>= 0.5)
    alpha[7, 3] = 0.4                 # not covered enough
    fake = FakeRender(torch.zeros(H, W, 3), obs_depth * alpha, alpha)  # depth agrees where covered
    m = Mapper(cfg, frames, render_fn=fake)
    m.gaussians.add(torch.zeros(1, 3), torch.zeros(1, 3), torch.ones(1) * 0.1, torch.ones(1) * 0.5)  # non-empty map
    expect = (alpha < 0.5) & (obs_depth > 0)
    mask = m.densify_mask(0)
    assert torch.equal(mask, expect)
    n = m.densify(0)
    assert n == int(expect.sum()) and len(m.gaussians) == n + 1
    g = m.gaussians
    new = slice(1, None)
    # each new Gaussian sits on the back-projected pixel, with the observed colour, 0.5 opacity,
    # and radius = depth / mean focal
    pts = backproject(frames.depth[0], frames.intr, c2w[0])[expect.numpy()]
    np.testing.assert_allclose(g.means[new].detach().numpy(), pts, atol=1e-5)
    uv, z = project(g.means[new].detach().double().numpy(), frames.intr, c2w[0])
    vv, uu = np.nonzero(expect.numpy())
    np.testing.assert_allclose(uv, np.stack([uu, vv], 1), atol=1e-3)
    np.testing.assert_allclose(g.rgb[new].detach().numpy(), frames.rgb[0][expect.numpy()] / 255.0, atol=1e-6)
    np.testing.assert_allclose(g.opacity[new].detach().numpy(), 0.5, atol=1e-6)
    f = 0.5 * (frames.intr.fx + frames.intr.fy)
    np.testing.assert_allclose(g.radius[new].detach().numpy(), z / f, rtol=1e-5)


def test_densify_where_rendered_depth_is_far_behind():
    rgb, depth, c2w, intr = wall_scene(n=1)
    cfg = cfg_fast()
    frames = prepare_frames(rgb, depth, c2w, intr, cfg)
    H, W = intr.height, intr.width
    obs = torch.as_tensor(frames.depth[0])
    r_depth = obs + 0.001 * torch.linspace(-1, 1, H * W).view(H, W)   # small errors, median ~5e-4
    r_depth[2:4, 2:6] = obs[2:4, 2:6] + 1.0      # rendered surface behind the observed one: densify
    r_depth[10:12, 10:14] = obs[10:12, 10:14] - 1.0  # rendered in front (occluder): no densification
    fake = FakeRender(torch.zeros(H, W, 3), r_depth, torch.ones(H, W))
    m = Mapper(cfg, frames, render_fn=fake)
    m.gaussians.add(torch.zeros(1, 3), torch.zeros(1, 3), torch.ones(1) * 0.1, torch.ones(1) * 0.5)
    expect = torch.zeros(H, W, dtype=torch.bool)
    expect[2:4, 2:6] = True
    assert torch.equal(m.densify_mask(0), expect)


def test_densify_pixel_stride_cycles_the_grid_and_scales_radius():
    rgb, depth, c2w, intr = wall_scene(n=1)
    cfg = cfg_fast(densify_pixel_stride=2)
    frames = prepare_frames(rgb, depth, c2w, intr, cfg)
    masks = []
    for phase in range(4):
        m = Mapper(cfg, frames)          # empty map: every valid pixel is a candidate
        masks.append(m.densify_mask(0, grid_phase=phase))
    total = torch.stack(masks).sum(0)
    assert torch.equal(total, torch.ones_like(total))  # the 4 phases tile the image exactly once
    assert int(masks[0].sum()) == intr.width * intr.height // 4
    m = Mapper(cfg, frames)
    m.densify(0)
    f = 0.5 * (frames.intr.fx + frames.intr.fy)
    d = torch.as_tensor(frames.depth[0])[masks[0]]
    np.testing.assert_allclose(m.gaussians.radius.detach().numpy(), (2 * d / f).numpy(), rtol=1e-5)


# ------------------------------------------------------------------ optimisation
def test_psnr_rises_with_optimisation():
    torch.manual_seed(0)
    rgb, depth, c2w, intr = wall_scene(n=1, W=32, H=24)
    cfg = cfg_fast()
    frames = prepare_frames(rgb, depth, c2w, intr, cfg)
    m = Mapper(cfg, frames)
    m.densify(0)
    before, d_before = m.frame_metrics(0)
    opt = m.gaussians.optimizer(m.lr)
    for it in range(25):
        m._step(opt, 0, it)
    after, d_after = m.frame_metrics(0)
    assert after > before + 1.0, (before, after)
    assert np.isfinite(d_after) and d_after < 0.1


def test_colour_loss_and_psnr_ignore_pixels_without_depth():
    rgb, depth, c2w, intr = wall_scene(n=1)
    depth[0, :, :10] = 0
    H, W = intr.height, intr.width
    frames = prepare_frames(rgb, depth, c2w, intr, cfg_fast())
    obs = torch.as_tensor(frames.rgb[0]).float() / 255
    d = torch.as_tensor(frames.depth[0])
    garbage = obs.clone()
    garbage[:, :10] = torch.rand(H, 10, 3)                 # wrong colour only where depth is invalid
    m = Mapper(cfg_fast(), frames, render_fn=FakeRender(garbage, d, torch.ones(H, W)))
    out = RenderOutput(garbage, d, torch.ones(H, W))
    assert float(m.loss(out, obs, d)) == pytest.approx(0.0, abs=1e-6)
    assert m.psnr_of(garbage, obs, d) == pytest.approx(100.0)
    full = Mapper(cfg_fast(mask_invalid_depth=False), frames)
    assert float(full.loss(out, obs, d)) > 0.01 and full.psnr_of(garbage, obs, d) < 30


def test_optimizer_uses_splatam_learning_rates():
    g = Gaussians.from_activated(torch.zeros(3, 3), torch.full((3, 3), 0.5), torch.full((3,), 0.01), torch.full((3,), 0.5))
    from pipeline.splat.gaussians import LearningRates

    opt = g.optimizer(LearningRates.from_config(ReconConfig()))
    lrs = {grp["name"]: grp["lr"] for grp in opt.param_groups}
    assert lrs == {"means": 1e-4, "rgb": 2.5e-3, "log_radius": 1e-3, "logit_opacity": 0.05}
    assert opt.defaults["eps"] == 1e-15
    assert opt.param_groups[0]["params"][0] is g.means


# ------------------------------------------------------------------ keyframe retrieval
def test_keyframe_probabilities_follow_inverse_psnr_to_the_fourth():
    p = keyframe_probabilities(np.array([10.0, 20.0]))
    np.testing.assert_allclose(p, [16 / 17, 1 / 17])
    rng = np.random.default_rng(0)
    x = rng.uniform(5, 40, 9)
    w = (1 / x) ** 4
    np.testing.assert_allclose(keyframe_probabilities(x), w / w.sum(), rtol=1e-12)
    np.testing.assert_allclose(keyframe_probabilities(np.array([0.0, 1.0, -3.0])), [1 / 3] * 3)  # clamped at 1 dB


def test_sampled_keyframes_match_the_probabilities():
    rgb, depth, c2w, intr = wall_scene(n=4)
    cfg = cfg_fast()
    m = Mapper(cfg, prepare_frames(rgb, depth, c2w, intr, cfg))
    m.mapped = [0, 1, 2, 3]
    m.psnr_table = {0: 12.0, 1: 15.0, 2: 20.0, 3: 30.0}
    draws = np.array(m.sample_keyframes(40_000))
    freq = np.bincount(draws, minlength=4) / len(draws)
    expect = keyframe_probabilities(np.array([12.0, 15.0, 20.0, 30.0]))
    np.testing.assert_allclose(freq, expect, atol=0.01)
    assert freq[0] > freq[1] > freq[2] > freq[3]


def _count_targets(cfg, n=3):
    rgb, depth, c2w, intr = wall_scene(n=n)
    frames = prepare_frames(rgb, depth, c2w, intr, cfg)
    H, W = intr.height, intr.width
    fake = FakeRender(torch.full((H, W, 3), 0.5), torch.as_tensor(frames.depth[0]), torch.ones(H, W))
    m = Mapper(cfg, frames, render_fn=fake)
    per_frame = []
    for i in range(n):
        fake.calls.clear()
        m.map_frame(i)
        per_frame.append(len(fake.calls))
    return per_frame


def test_keyframes_off_spends_p2_on_the_current_frame_or_nothing():
    # render calls per mapped frame: 1 densify (none for the empty map of the first frame)
    # + p1 + p2 optimisation + 1 metrics (no table refresh in the window)
    on = _count_targets(cfg_fast(iters_current=3, iters_keyframes=5, psnr_refresh_every=100))
    off_cur = _count_targets(cfg_fast(iters_current=3, iters_keyframes=5, keyframes=False))
    off_none = _count_targets(cfg_fast(iters_current=3, iters_keyframes=5, keyframes=False, no_keyframes_iters="none"))
    assert on == [3 + 5 + 1] + [1 + 3 + 5 + 1] * 2
    assert off_cur == [3 + 5 + 1] + [1 + 3 + 5 + 1] * 2
    assert off_none == [3 + 1] + [1 + 3 + 1] * 2


def test_keyframe_iterations_render_past_frames_only():
    rgb, depth, c2w, intr = wall_scene(n=3)
    cfg = cfg_fast(iters_current=2, iters_keyframes=6, psnr_refresh_every=100)
    frames = prepare_frames(rgb, depth, c2w, intr, cfg)
    H, W = intr.height, intr.width
    fake = FakeRender(torch.full((H, W, 3), 0.5), torch.as_tensor(frames.depth[0]), torch.ones(H, W))
    m = Mapper(cfg, frames, render_fn=fake)
    m.map_frame(0)
    m.map_frame(1)
    fake.calls.clear()
    m.map_frame(2)
    views = [tuple(c.viewmat.flatten().tolist()) for c in fake.calls]
    cur = tuple(m._frame(2)[2].viewmat.flatten().tolist())
    past = {tuple(m._frame(j)[2].viewmat.flatten().tolist()) for j in (0, 1)}
    assert views[:3] == [cur] * 3                 # densify + p1 on the current frame
    assert all(v in past for v in views[3:9])     # p2 on past frames
    assert views[9] == cur                        # final metrics


# ------------------------------------------------------------------ pruning
def test_prune_rule():
    radius = torch.tensor([0.01, 0.01, 0.01, 0.2, 0.09, 0.11])
    opacity = torch.tensor([0.004, 0.006, 0.5, 0.5, 0.5, 0.001])
    g = Gaussians.from_activated(torch.arange(18.0).view(6, 3), torch.full((6, 3), 0.5), radius, opacity)
    scene_r = 1.0
    drop = g.prune_mask(0.005, 0.1 * scene_r)
    assert drop.tolist() == [True, False, False, True, False, True]
    assert g.prune(0.005, 0.1 * scene_r) == 3
    np.testing.assert_allclose(g.means[:, 0].detach().numpy(), [3.0, 6.0, 12.0])


def test_scene_radius_is_max_depth_over_ratio():
    d = np.zeros((2, 4, 4), np.float32)
    d[0, 1, 1], d[1, 2, 3] = 2.0, 4.5
    assert scene_radius(d, 3.0) == pytest.approx(1.5)
    assert scene_radius(np.zeros((1, 2, 2)), 3.0) == 0.0


def test_map_frame_prunes_transparent_and_huge_gaussians():
    rgb, depth, c2w, intr = wall_scene(n=1)
    cfg = cfg_fast(iters_current=1, iters_keyframes=0)
    frames = prepare_frames(rgb, depth, c2w, intr, cfg)
    H, W = intr.height, intr.width
    fake = FakeRender(torch.zeros(H, W, 3), torch.as_tensor(frames.depth[0]), torch.ones(H, W))
    m = Mapper(cfg, frames, render_fn=fake, radius_of_scene=1.0)
    m.gaussians.add(torch.zeros(3, 3), torch.zeros(3, 3), torch.tensor([0.01, 0.5, 0.01]), torch.tensor([0.001, 0.5, 0.5]))
    r = m.map_frame(0)
    assert r.n_pruned == 2 and len(m.gaussians) == 1 and r.n_added == 0


# ------------------------------------------------------------------ bad input
def test_nan_during_optimisation_raises_stage_failed_naming_the_frame():
    rgb, depth, c2w, intr = wall_scene(n=2)
    cfg = cfg_fast()
    frames = prepare_frames(rgb, depth, c2w, intr, cfg, frame_ids=np.array([40, 41]))
    m = Mapper(cfg, frames)
    m.map_frame(0)
    with torch.no_grad():
        m.gaussians.means[0] = float("nan")
    with pytest.raises(StageFailed, match="frame 41"):
        m.map_frame(1)


def test_nan_from_the_renderer_is_caught():
    rgb, depth, c2w, intr = wall_scene(n=1)
    cfg = cfg_fast()
    frames = prepare_frames(rgb, depth, c2w, intr, cfg, frame_ids=np.array([7]))
    H, W = intr.height, intr.width
    color = torch.zeros(H, W, 3)
    color[3, 3, 0] = float("inf")
    m = Mapper(cfg, frames, render_fn=FakeRender(color, torch.ones(H, W), torch.ones(H, W)))
    m.gaussians.add(torch.zeros(1, 3), torch.zeros(1, 3), torch.ones(1) * 0.1, torch.ones(1) * 0.5)
    with pytest.raises(StageFailed, match="frame 7"):
        m.map_frame(0)


def test_frames_without_valid_depth_are_skipped_and_counted():
    rgb, depth, c2w, intr = wall_scene(n=4)
    depth[1] = 0
    depth[2] = np.nan
    res = reconstruct(prepare_frames(rgb, depth, c2w, intr, cfg_fast()), cfg_fast())
    assert res.summary["skipped_no_depth"] == 2 and res.summary["skipped_frames"] == [1, 2]
    mapping = res.metrics[res.metrics.kind == "mapping"]
    assert mapping.frame.tolist() == [0, 3]
    assert res.metrics[res.metrics.kind == "eval"].frame.tolist() == [0, 1, 2, 3]
    with pytest.raises(UserError, match="valid depth"):
        reconstruct(prepare_frames(rgb, np.zeros_like(depth), c2w, intr, cfg_fast()), cfg_fast())


def test_non_rigid_poses_are_user_errors():
    rgb, depth, c2w, intr = wall_scene(n=3)
    bad = c2w.copy()
    bad[2, :3, :3] *= 1.5
    with pytest.raises(UserError, match="frame 2"):
        prepare_frames(rgb, depth, bad, intr, cfg_fast())
    bad = c2w.copy()
    bad[1, 0, 3] = np.nan
    with pytest.raises(UserError, match="frame 1"):
        prepare_frames(rgb, depth, bad, intr, cfg_fast())
    with pytest.raises(UserError, match="poses of shape"):
        prepare_frames(rgb, depth, c2w[:2], intr, cfg_fast())


@pytest.mark.parametrize("field,value", [("frame_stride", 0), ("no_keyframes_iters", "half"),
                                         ("densify_pixel_stride", 0), ("depth_downsample", "mean")])
def test_bad_config_values_are_user_errors(field, value):
    rgb, depth, c2w, intr = wall_scene(n=1)
    frames = prepare_frames(rgb, depth, c2w, intr, cfg_fast())
    with pytest.raises(UserError, match=f"recon.{field}"):
        Mapper(cfg_fast(**{field: value}), frames)


# ------------------------------------------------------------------ frames and the whole recording
def test_downsample_depth_takes_the_nearest_valid_surface():
    d = np.array([[1.0, 5.0, 2.0, 2.0],
                  [5.0, 5.0, 0.0, 0.0],
                  [0.0, 0.0, 3.0, 3.5],
                  [0.0, 0.0, 3.5, 3.0]], np.float32)
    np.testing.assert_array_equal(downsample_depth(d, 2, 2, "min"), [[1.0, 2.0], [0.0, 3.0]])
    near = downsample_depth(d, 2, 2, "nearest")
    assert set(np.unique(near)) <= set(np.unique(d))   # never a blend of two surfaces
    # a non-integer factor (3 -> 2): high-res pixel i belongs to low-res floor((i + 0.5) 2 / 3),
    # i.e. bins {0} and {1, 2} per axis
    e = np.arange(1, 10, dtype=np.float32).reshape(3, 3)
    np.testing.assert_array_equal(downsample_depth(e, 2, 2, "min"), [[1.0, 2.0], [4.0, 5.0]])
    # NaN / negative depth is invalid (0) at any scale
    f = np.array([[np.nan, -1.0], [2.0, np.inf]], np.float32)
    np.testing.assert_array_equal(downsample_depth(f, 2, 2), [[0.0, 0.0], [2.0, 0.0]])


def test_prepare_frames_scales_resolution_and_intrinsics():
    rgb, depth, c2w, intr = wall_scene(n=2, W=32, H=24)
    frames = prepare_frames(rgb, depth, c2w, intr, cfg_fast(resolution_scale=0.5))
    assert frames.rgb.shape == (2, 12, 16, 3) and frames.depth.shape == (2, 12, 16)
    assert frames.intr == intr.scaled(0.5)
    # low-res depth still matches the wall: back-projected points lie on z = -3
    pts = backproject(frames.depth[0], frames.intr, c2w[0])
    np.testing.assert_allclose(pts[..., 2], -3.0, atol=0.05)


def test_reconstruct_end_to_end_tables_and_determinism():
    rgb, depth, c2w, intr = wall_scene(n=5)
    cfg = cfg_fast(frame_stride=2, seed=3)
    frames = prepare_frames(rgb, depth, c2w, intr, cfg)
    a = reconstruct(frames, cfg)
    assert mapped_positions(5, 2) == [0, 2, 4]
    mt = a.metrics
    assert mt[mt.kind == "mapping"].frame.tolist() == [0, 2, 4]
    assert mt[mt.kind == "eval"].frame.tolist() == [0, 1, 2, 3, 4]
    assert set(mt.columns) == {"frame", "psnr", "depth_l1", "n_gaussians", "seconds", "kind"}
    ev = mt[mt.kind == "eval"]
    assert a.summary["mean_psnr"] == pytest.approx(ev.psnr.mean())
    assert a.summary["mean_depth_l1"] == pytest.approx(ev.depth_l1.mean())
    assert a.summary["n_gaussians"] == len(a.gaussians) > 0 and a.summary["keyframes"] is True
    assert ev.psnr.min() > 12.0                  # the wall is reconstructed, unmapped frames included
    assert sorted(a.comparisons) == [0, 4]
    assert a.comparisons[0].shape == (2 * intr.height, 2 * intr.width, 3) and a.comparisons[0].dtype == np.uint8
    b = reconstruct(frames, cfg)
    for k, v in a.gaussians.to_numpy().items():
        np.testing.assert_array_equal(v, b.gaussians.to_numpy()[k])
    np.testing.assert_array_equal(a.metrics.psnr.to_numpy(), b.metrics.psnr.to_numpy())
