"""The ray-cast sensor: depth of planar faces equals the analytic value; ids and colours are sane."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.camera import Intrinsics, backproject, look_at
from pipeline.world.agent import AgentState
from pipeline.world.geometry import box_mesh, cylinder_mesh, sphere_mesh
from pipeline.world.render import Renderer, camera_intrinsics, value_noise
from pipeline.world.config import CameraConfig

INTR = Intrinsics(40, 30, 30.0, 30.0, 19.5, 14.5)


def _box_renderer(lo, hi, inst_id=7, colour=(0.5, 0.4, 0.3), tex=0):
    v, t = box_mesh(np.asarray(lo, float), np.asarray(hi, float))
    return Renderer(v, t, np.full(len(t), inst_id), np.tile(colour, (len(t), 1)), np.full(len(t), tex))


def test_facing_wall_depth_is_its_distance():
    # wall face at z = -4 (world), camera at the origin looking along -z: every pixel has z-depth 4
    r = _box_renderer((-20, -20, -5), (20, 20, -4))
    c2w = look_at(np.zeros(3), np.array([0.0, 0.0, -1.0]))
    fr = r.render(c2w, INTR)
    np.testing.assert_allclose(fr.depth, 4.0, atol=1e-5)
    assert (fr.instance == 7).all()
    assert fr.rgb.dtype == np.uint8 and fr.rgb.shape == (30, 40, 3) and fr.rgb.max() > 0


@settings(max_examples=25, deadline=None)
@given(dist=st.floats(0.6, 4.5), yaw=st.floats(-35, 35), pitch=st.floats(-20, 20), x=st.floats(-1, 1))
def test_oblique_wall_depth_matches_ray_plane_intersection(dist, yaw, pitch, x):
    r = _box_renderer((-50, -50, -dist - 1.0), (50, 50, -dist))
    state = AgentState(x, 0.0, yaw, pitch)
    c2w = state.c2w(cam_height_m=1.0)
    fr = r.render(c2w, INTR)
    # analytic: world point on the plane z = -dist along each pixel ray; its camera z is the depth
    u, v = np.meshgrid(np.arange(40.0), np.arange(30.0))
    d_cam = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones_like(u)], -1)
    d_w = d_cam @ c2w[:3, :3].T
    t = (-dist - c2w[2, 3]) / d_w[..., 2]
    np.testing.assert_allclose(fr.depth, t, rtol=1e-4, atol=1e-4)
    # and back-projection of the depth lands on the plane
    pts = backproject(fr.depth, INTR, c2w)
    np.testing.assert_allclose(pts[..., 2], -dist, atol=1e-3)


def test_box_in_front_of_wall_depth_and_instances():
    v1, t1 = box_mesh(np.array([-10.0, -10, -6]), np.array([10.0, 10, -5]))     # wall at 5 m
    v2, t2 = box_mesh(np.array([-0.5, -0.5, -2.5]), np.array([0.5, 0.5, -2.0]))  # box face at 2 m
    v = np.concatenate([v1, v2])
    t = np.concatenate([t1, t2 + len(v1)])
    inst = np.concatenate([np.full(len(t1), 1), np.full(len(t2), 2)])
    r = Renderer(v, t, inst, np.full((len(t), 3), 0.5), np.zeros(len(t), int))
    c2w = look_at(np.zeros(3), np.array([0.0, 0.0, -1.0]))
    fr = r.render(c2w, INTR, depth_range=(0.5, 4.0))
    centre = fr.instance[14:16, 19:21]
    assert (centre == 2).all()
    np.testing.assert_allclose(fr.depth[fr.instance == 2], 2.0, atol=1e-5)
    # the wall at 5 m is beyond depth_max = 4 m: invalid (0) but still labelled
    assert (fr.instance == 1).any() and (fr.depth[fr.instance == 1] == 0).all()
    # the box projects to the analytic square: |x| <= 0.5 at z = 2 -> |u - cx| <= fx * 0.25
    u = np.arange(40)
    cols = np.nonzero((fr.instance == 2).any(0))[0]
    expect = u[np.abs(u - INTR.cx) <= INTR.fx * 0.5 / 2.0]
    assert set(cols) == set(expect)


def test_camera_intrinsics_scale_and_stretch_option():
    cam = CameraConfig()
    intr = camera_intrinsics(cam)
    assert (intr.width, intr.height) == (160, 120)
    np.testing.assert_allclose(intr.fx, 388.19 / 4)
    s = camera_intrinsics(CameraConfig(hfov_deg=42.0, resolution_scale=1.0))
    np.testing.assert_allclose(s.hfov_deg, 42.0, atol=1e-9)


def test_meshes_are_closed_and_inside_their_boxes():
    lo, hi = np.array([0.0, 1.0, 2.0]), np.array([1.0, 3.0, 2.5])
    for fn in (box_mesh, cylinder_mesh, sphere_mesh):
        v, t = fn(lo, hi)
        assert (v >= lo - 1e-9).all() and (v <= hi + 1e-9).all()
        # closed surface: every edge is shared by exactly two triangles
        e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
        _, counts = np.unique(e, axis=0, return_counts=True)
        assert (counts == 2).all(), fn.__name__


def test_textures_are_not_flat():
    r = _box_renderer((-20, -20, -5), (20, 20, -4), tex=4)  # wood
    fr = r.render(look_at(np.zeros(3), np.array([0.0, 0.0, -1.0])), INTR)
    assert fr.rgb.reshape(-1, 3).std(0).max() > 3.0
    n = value_noise(np.random.default_rng(0).uniform(-5, 5, (1000, 3)))
    assert n.min() >= 0 and n.max() < 1 and n.std() > 0.05


def test_lazy_frame_colours_only_when_looked_at(monkeypatch):
    """render_lazy: depth and instances from the ray cast alone; the colour (texture + shading) is computed on
    the first access of ``rgb``, once, and equals :meth:`Renderer.render`'s; depth noise draws the same."""
    import pipeline.world.render as render_mod

    r = _box_renderer((-0.5, -0.5, -2.5), (0.5, 0.5, -2.0), tex=1)
    c2w = look_at(np.array([0.2, 0.1, 0.0]), np.array([0.0, 0.0, -2.0]))
    calls = []
    real = render_mod.texture_factor
    monkeypatch.setattr(render_mod, "texture_factor", lambda *a: calls.append(1) or real(*a))
    eager = r.render(c2w, INTR, (0.5, 4.0), 0.01, np.random.default_rng(3))
    assert len(calls) == 1
    lazy = r.render_lazy(c2w, INTR, (0.5, 4.0), 0.01, np.random.default_rng(3))
    assert len(calls) == 1                                     # nothing coloured yet
    np.testing.assert_array_equal(lazy.depth, eager.depth)
    np.testing.assert_array_equal(lazy.instance, eager.instance)
    assert (lazy.instance == 7).any() and (lazy.instance == -1).any()
    np.testing.assert_array_equal(lazy.rgb, eager.rgb)
    np.testing.assert_array_equal(lazy.rgb, eager.rgb)
    assert len(calls) == 2                                     # coloured once, then kept
