"""The reconstruct stage through the real runner, on a hand-made explore artifact (a textured wall)."""

import numpy as np
import pyarrow as pa
import pytest
import torch

import stages.reconstruct
from pipeline.camera import Intrinsics, look_at, pixel_rays
from pipeline.errors import StageFailed, UserError
from pipeline.runner import Stage, StageSpec, compose, run_target
from pipeline.splat.ply import read_ply

INTR = Intrinsics.from_hfov(32, 24, 45.0)
N_FRAMES = 6


def wall_frames(n=N_FRAMES):
    rgbs, depths, c2ws = [], [], []
    for k in range(n):
        eye = np.array([0.2 * k - 0.5, 1.0, 0.0])
        c2w = look_at(eye, eye + np.array([0.05 * (k - 2.5), 0.0, -1.0]))
        rays = pixel_rays(INTR) @ c2w[:3, :3].T
        t = -3.0 / rays[..., 2]
        p = eye + rays * t[..., None]
        col = np.stack([0.5 + 0.4 * np.sin(3 * p[..., 0]), 0.5 + 0.4 * np.cos(2 * p[..., 1]),
                        np.where((np.floor(2 * p[..., 0]) + np.floor(2 * p[..., 1])) % 2 == 0, 0.8, 0.2)], -1)
        rgbs.append((col * 255 + 0.5).astype(np.uint8))
        depths.append(t.astype(np.float16))
        c2ws.append(c2w)
    return np.stack(rgbs), np.stack(depths), np.stack(c2ws)


def make_explore(c2w_edit=None):
    def fake_explore(ctx):
        rgb, depth, c2w = wall_frames()
        if c2w_edit is not None:
            c2w_edit(c2w)
        ctx.out.write_arrays("frames", {"rgb": rgb, "depth": depth})
        order = np.arange(N_FRAMES)[::-1]  # rows out of order: the stage sorts by frame
        ctx.out.write_table("trajectory", pa.table({
            "frame": pa.array(order.astype(np.int32)),
            "c2w": pa.FixedSizeListArray.from_arrays(pa.array(c2w[order].reshape(-1)), 16)}))
        ctx.out.attrs.update({"intrinsics": INTR.to_dict(), "depth_range": [0.5, 5.0]})
    return fake_explore


def registry(explore_fn):
    return {"explore": Stage(StageSpec("explore", 1, (), ()), explore_fn),
            "reconstruct": Stage(stages.reconstruct.SPEC, stages.reconstruct.run)}


def overrides(root, *extra):
    return [f"paths.artifacts={root}", "runtime.progress=false", "recon=fast", "recon.frame_stride=2",
            "recon.backend=numba", "recon.device=cpu", *extra]


@pytest.fixture(scope="module")
def art(tmp_path_factory):
    root = tmp_path_factory.mktemp("artifacts")
    cfg = compose(overrides(root))
    return run_target(cfg, "reconstruct", registry=registry(make_explore()), report=lambda s: None)["reconstruct"], root


def test_outputs_follow_the_contract(art):
    a, _ = art
    g = a.zarr("gaussians")
    n = g["means"].shape[0]
    assert n > 0 and a.attrs["n_gaussians"] == n
    assert g["means"].shape == (n, 3) and g["rgb"].shape == (n, 3)
    assert g["log_radius"].shape == (n,) and g["logit_opacity"].shape == (n,)
    assert all(g[k].dtype == np.float32 for k in ("means", "rgb", "log_radius", "logit_opacity"))
    means = np.asarray(g["means"][:])
    assert np.abs(np.median(means[:, 2]) + 3.0) < 0.05  # Gaussians on the wall z = -3
    rgb = np.asarray(g["rgb"][:])
    assert rgb.min() >= 0 and rgb.max() <= 1
    m = a.table("frames_metrics")
    assert set(m.columns) == {"frame", "psnr", "depth_l1", "n_gaussians", "seconds", "kind"}
    assert m[m.kind == "mapping"].frame.tolist() == [0, 2, 4]
    assert m[m.kind == "eval"].frame.tolist() == list(range(N_FRAMES))
    ev = m[m.kind == "eval"]
    assert a.attrs["mean_psnr"] == pytest.approx(ev.psnr.mean())
    assert a.attrs["mean_depth_l1"] == pytest.approx(ev.depth_l1.mean())
    assert a.attrs["keyframes"] is True and a.attrs["skipped_no_depth"] == 0
    assert a.manifest["summary"]["mean_psnr"] == pytest.approx(a.attrs["mean_psnr"])
    ply = read_ply(a.file("gaussians.ply"))
    np.testing.assert_array_equal(ply["means"], means)
    np.testing.assert_allclose(ply["rgb"], rgb, atol=2e-7)
    pngs = a.attrs["comparisons"]
    assert len(pngs) == 2 and all(a.file(p).stat().st_size > 0 for p in pngs)
    import cv2

    img = cv2.imread(str(a.file(pngs[0])))
    assert img.shape == (2 * INTR.height, 2 * INTR.width, 3)


def test_cached_rerun_and_keyframes_off_is_another_key(art):
    a, root = art
    again = run_target(compose(overrides(root)), "reconstruct", registry=registry(make_explore()),
                       report=lambda s: None)["reconstruct"]
    assert again.key == a.key and again.path == a.path
    off = run_target(compose(overrides(root, "recon.keyframes=false")), "reconstruct",
                     registry=registry(make_explore()), report=lambda s: None)["reconstruct"]
    assert off.key != a.key and off.attrs["keyframes"] is False


def test_non_rigid_pose_is_a_user_error(tmp_path):
    def shear(c2w):
        c2w[3, 0, 1] = 0.3
    with pytest.raises(UserError, match="frame 3"):
        run_target(compose(overrides(tmp_path)), "reconstruct", registry=registry(make_explore(shear)),
                   report=lambda s: None)
    assert not list((tmp_path / "demo" / "reconstruct").glob("*/manifest.json"))


def test_nan_during_optimisation_stops_and_keeps_the_cache_valid(tmp_path, monkeypatch):
    import pipeline.splat.mapping as mapping
    from pipeline.splat import render

    _, _, c2w = wall_frames()
    bad_view = mapping.make_camera(c2w[4], INTR, "cpu").viewmat

    def nan_at_frame_4():
        def fn(*args, **kw):
            out = render(*args, **kw)
            if torch.equal(args[4].viewmat, bad_view):   # the renderer "blows up" on frame 4
                out.color = out.color * float("nan")
            return out
        return fn

    monkeypatch.setattr(mapping, "_default_render", nan_at_frame_4)
    with pytest.raises(StageFailed, match="frame 4"):
        run_target(compose(overrides(tmp_path)), "reconstruct", registry=registry(make_explore()), report=lambda s: None)
    recon_dir = tmp_path / "demo" / "reconstruct"
    assert not list(recon_dir.glob("*/manifest.json"))       # nothing half-written was committed
    assert not [p for p in recon_dir.iterdir() if ".tmp-" in p.name]
    assert list((tmp_path / "demo" / "explore").glob("*/manifest.json"))  # upstream stays cached
