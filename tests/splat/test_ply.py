"""Standard 3DGS .ply export (INRIA layout) and import."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from plyfile import PlyData

from pipeline.errors import UserError
from pipeline.splat.ply import PROPERTIES, SH_C0, read_ply, read_ply_vertices, write_ply


def _gaussians(n, seed=0):
    rng = np.random.default_rng(seed)
    return dict(
        means=rng.normal(size=(n, 3)).astype(np.float32) * 3,
        rgb=rng.random((n, 3)).astype(np.float32),
        log_radius=np.log(rng.uniform(0.005, 0.2, n)).astype(np.float32),
        logit_opacity=rng.normal(size=n).astype(np.float32) * 2,
    )


def test_layout_is_the_inria_one(tmp_path):
    g = _gaussians(5)
    path = write_ply(tmp_path / "g.ply", **g)
    ply = PlyData.read(str(path))
    assert [e.name for e in ply.elements] == ["vertex"]
    v = ply["vertex"]
    assert [p.name for p in v.properties] == list(PROPERTIES)
    assert all(v.data.dtype[p] == np.dtype("<f4") for p in PROPERTIES)
    assert ply.text is False and ply.byte_order == "<"
    d = v.data
    # pre-activation values: SH DC, logit opacity, log scale (isotropic), identity quaternion (w first)
    np.testing.assert_allclose(d["f_dc_0"], (g["rgb"][:, 0].astype(np.float64) - 0.5) / SH_C0, rtol=1e-6)
    np.testing.assert_array_equal(d["opacity"], g["logit_opacity"])
    for k in range(3):
        np.testing.assert_array_equal(d[f"scale_{k}"], g["log_radius"])
    np.testing.assert_array_equal(np.stack([d[f"rot_{k}"] for k in range(4)], 1), np.tile([1, 0, 0, 0], (5, 1)))
    np.testing.assert_array_equal(np.stack([d["nx"], d["ny"], d["nz"]], 1), 0)


def test_grey_is_zero_sh():
    from pipeline.splat.ply import rgb_to_sh_dc, sh_dc_to_rgb

    assert np.all(rgb_to_sh_dc(np.full(3, 0.5)) == 0)
    assert np.allclose(sh_dc_to_rgb(np.array([1.0])), 0.5 + SH_C0)


@given(st.integers(0, 300), st.integers(0, 2**31 - 1))
@settings(max_examples=25, deadline=None)
def test_round_trip(tmp_path_factory, n, seed):
    path = tmp_path_factory.mktemp("ply") / "g.ply"
    g = _gaussians(n, seed)
    write_ply(path, **g)
    back = read_ply(path)
    for k in ("means", "log_radius", "logit_opacity"):
        assert back[k].dtype == np.float32
        np.testing.assert_array_equal(back[k], g[k])          # bit-exact
    # colour goes through f_dc = (rgb - 0.5) / C0 in float32: exact up to float32 rounding
    np.testing.assert_allclose(back["rgb"], g["rgb"], rtol=0, atol=2e-7)
    # and the stored pre-activation values themselves survive a second write bit-exactly
    path2 = path.with_name("again.ply")
    write_ply(path2, **back)
    a, b = read_ply_vertices(path), read_ply_vertices(path2)
    for p in PROPERTIES:
        if p.startswith("f_dc"):
            np.testing.assert_allclose(a[p], b[p], rtol=0, atol=1e-6)
        else:
            np.testing.assert_array_equal(a[p], b[p])


def test_reads_files_with_extra_properties_and_anisotropic_scales(tmp_path):
    from plyfile import PlyElement

    n = 4
    props = list(PROPERTIES) + [f"f_rest_{i}" for i in range(3)]
    v = np.zeros(n, dtype=[(p, "f4") for p in props])
    v["x"] = np.arange(n)
    v["scale_0"], v["scale_1"], v["scale_2"] = np.log(0.1), np.log(0.2), np.log(0.4)
    v["opacity"] = 1.5
    PlyData([PlyElement.describe(v, "vertex")]).write(str(tmp_path / "x.ply"))
    g = read_ply(tmp_path / "x.ply")
    np.testing.assert_array_equal(g["means"][:, 0], np.arange(n))
    np.testing.assert_allclose(np.exp(g["log_radius"]), 0.2, rtol=1e-6)   # geometric mean radius
    np.testing.assert_array_equal(g["logit_opacity"], 1.5)
    np.testing.assert_allclose(g["rgb"], 0.5)


def test_bad_files_are_user_errors(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        read_ply(tmp_path / "missing.ply")
    (tmp_path / "junk.ply").write_bytes(b"not a ply at all")
    with pytest.raises(UserError, match="could not be parsed"):
        read_ply(tmp_path / "junk.ply")
    from plyfile import PlyElement

    v = np.zeros(2, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    PlyData([PlyElement.describe(v, "vertex")]).write(str(tmp_path / "points.ply"))
    with pytest.raises(UserError, match="lacks 3DGS properties"):
        read_ply(tmp_path / "points.ply")
