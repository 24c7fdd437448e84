"""Standard 3D Gaussian Splatting ``.ply`` export and import (INRIA layout).

One ``vertex`` element, binary little-endian, float32 properties in this order::

    x y z  nx ny nz  f_dc_0 f_dc_1 f_dc_2  opacity  scale_0 scale_1 scale_2  rot_0 rot_1 rot_2 rot_3

Values are pre-activation, as 3DGS viewers expect: ``f_dc = (rgb - 0.5) / C0``
with ``C0 = 0.28209479177387814`` (the degree-0 spherical harmonic),
``opacity`` = logit of the opacity, ``scale_k`` = log radius (metres; isotropic,
so repeated three times), ``rot`` = identity quaternion ``(w, x, y, z) = (1, 0, 0, 0)``,
normals 0. Positions are in the pipeline's world frame (Habitat, y up).

Reading accepts any file with at least these properties (extra ones, e.g.
``f_rest_*``, are ignored). Anisotropic scales are read as the geometric mean
radius (mean of the three log scales).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.errors import UserError

SH_C0 = 0.28209479177387814

PROPERTIES = (
    "x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
    "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3",
)


def rgb_to_sh_dc(rgb: np.ndarray) -> np.ndarray:
    """Colour 0..1 -> degree-0 SH coefficient (float64 arithmetic, float32 result)."""
    return ((np.asarray(rgb, dtype=np.float64) - 0.5) / SH_C0).astype(np.float32)


def sh_dc_to_rgb(dc: np.ndarray) -> np.ndarray:
    """Degree-0 SH coefficient -> colour (not clipped; float64 arithmetic, float32 result)."""
    return (np.asarray(dc, dtype=np.float64) * SH_C0 + 0.5).astype(np.float32)


def to_vertex_array(means, rgb, log_radius, logit_opacity) -> np.ndarray:
    """Structured ``[N]`` array with :data:`PROPERTIES` (float32) from the pipeline's parameters."""
    means = np.asarray(means, dtype=np.float32).reshape(-1, 3)
    n = means.shape[0]
    rgb = np.asarray(rgb, dtype=np.float32).reshape(n, 3)
    log_radius = np.asarray(log_radius, dtype=np.float32).reshape(n)
    logit_opacity = np.asarray(logit_opacity, dtype=np.float32).reshape(n)
    v = np.zeros(n, dtype=[(p, "<f4") for p in PROPERTIES])
    v["x"], v["y"], v["z"] = means[:, 0], means[:, 1], means[:, 2]
    dc = rgb_to_sh_dc(rgb)
    v["f_dc_0"], v["f_dc_1"], v["f_dc_2"] = dc[:, 0], dc[:, 1], dc[:, 2]
    v["opacity"] = logit_opacity
    for k in range(3):
        v[f"scale_{k}"] = log_radius
    v["rot_0"] = 1.0
    return v


def write_ply(path: str | Path, means, rgb, log_radius, logit_opacity) -> Path:
    """Write Gaussians (means [N,3] m, rgb [N,3] 0..1, log_radius [N], logit_opacity [N]) as a 3DGS .ply."""
    v = to_vertex_array(means, rgb, log_radius, logit_opacity)
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(v)}"]
    header += [f"property float {p}" for p in PROPERTIES]
    header += ["end_header"]
    path = Path(path)
    with open(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode("ascii"))
        f.write(v.tobytes())
    return path


def read_ply_vertices(path: str | Path) -> np.ndarray:
    """The raw ``vertex`` element of a 3DGS .ply as a structured numpy array (any property set)."""
    from plyfile import PlyData

    path = Path(path)
    if not path.is_file():
        raise UserError(f"PLY file {path} does not exist; write it with pipeline.splat.ply.write_ply or pass an existing path")
    try:
        ply = PlyData.read(str(path))
    except Exception as e:  # plyfile raises several exception types on malformed input
        raise UserError(f"PLY file {path} could not be parsed ({type(e).__name__}: {e}); is it a 3DGS .ply?") from e
    if "vertex" not in [el.name for el in ply.elements]:
        raise UserError(f"PLY file {path} has no 'vertex' element; expected a 3DGS Gaussian .ply")
    data = ply["vertex"].data
    missing = [p for p in PROPERTIES if p not in data.dtype.names and not p.startswith(("n", "rot"))]
    if missing:
        raise UserError(f"PLY file {path} lacks 3DGS properties {missing}; expected the INRIA layout {' '.join(PROPERTIES)}")
    return data


def read_ply(path: str | Path) -> dict[str, np.ndarray]:
    """Read a 3DGS .ply into ``{means [N,3], rgb [N,3], log_radius [N], logit_opacity [N]}`` float32.

    ``means``, ``log_radius`` (isotropic files) and ``logit_opacity`` come back bit-exact;
    ``rgb`` goes through ``f_dc`` and comes back within float32 rounding (about 1e-7).
    """
    v = read_ply_vertices(path)
    f = lambda name: np.asarray(v[name], dtype=np.float32)  # noqa: E731
    means = np.stack([f("x"), f("y"), f("z")], axis=1)
    rgb = sh_dc_to_rgb(np.stack([f("f_dc_0"), f("f_dc_1"), f("f_dc_2")], axis=1))
    scales = np.stack([f("scale_0"), f("scale_1"), f("scale_2")], axis=1)
    if (scales == scales[:, :1]).all():
        log_radius = scales[:, 0].copy()
    else:
        log_radius = scales.astype(np.float64).mean(axis=1).astype(np.float32)
    return {"means": means, "rgb": rgb, "log_radius": log_radius, "logit_opacity": f("opacity")}
