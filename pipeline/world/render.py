"""Ray-cast sensor on Open3D's ``RaycastingScene`` (CPU): RGB, z-depth and instance ids.

One merged triangle mesh holds the whole house; per-triangle tables give each hit its
instance id, albedo and texture code. RGB = albedo x procedural solid texture (evaluated
at the world hit point, so it is consistent across views) x Lambert shading from a fixed
"ceiling light" direction plus a camera headlight. Depth is the z-depth in metres along the
optical axis of the OpenCV RDF camera (0 = outside ``[depth_min, depth_max]`` or no hit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from pipeline.camera import Intrinsics, pixel_rays
from pipeline.world.catalogue import TEXTURE_ID as T
from pipeline.world.config import CameraConfig


def camera_intrinsics(cam: CameraConfig, scaled: bool = True) -> Intrinsics:
    """Intrinsics of the configured camera, at ``resolution_scale`` when ``scaled``."""
    if cam.hfov_deg > 0:
        intr = Intrinsics.from_hfov(cam.width, cam.height, cam.hfov_deg)
    else:
        intr = Intrinsics(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy)
    return intr.scaled(cam.resolution_scale) if scaled and cam.resolution_scale != 1.0 else intr


@dataclass
class Frame:
    rgb: np.ndarray       # [H, W, 3] uint8
    depth: np.ndarray     # [H, W] float32 metres, 0 = invalid
    instance: np.ndarray  # [H, W] int32, -1 = no hit


def _hash3(i: np.ndarray, j: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Deterministic pseudo-random value in [0, 1) per integer lattice point (float64 math)."""
    h = np.sin(i * 12.9898 + j * 78.233 + k * 37.719) * 43758.5453
    return h - np.floor(h)


def value_noise(p: np.ndarray) -> np.ndarray:
    """Trilinear value noise of world points [N, 3] (lattice spacing 1) -> [N] in [0, 1)."""
    f = np.floor(p)
    t = p - f
    t = t * t * (3 - 2 * t)
    i, j, k = f[:, 0], f[:, 1], f[:, 2]
    out = np.zeros(len(p))
    for dx in (0, 1):
        wx = t[:, 0] if dx else 1 - t[:, 0]
        for dy in (0, 1):
            wy = t[:, 1] if dy else 1 - t[:, 1]
            for dz in (0, 1):
                wz = t[:, 2] if dz else 1 - t[:, 2]
                out += wx * wy * wz * _hash3(i + dx, j + dy, k + dz)
    return out


def texture_factor(tex: np.ndarray, p: np.ndarray, n: np.ndarray, inst: np.ndarray) -> np.ndarray:
    """Multiplicative albedo modulation [N, 3] for texture codes ``tex`` [N] at world points ``p`` [N, 3]
    with normals ``n`` [N, 3] (instance ids shift the pattern so equal materials differ)."""
    N = len(p)
    out = np.ones((N, 3))
    q = p + (inst[:, None] * np.array([0.37, 0.11, 0.73]))  # per-instance phase
    ax = np.argmax(np.abs(n), axis=1)
    # in-plane coordinates of the face: the two world axes orthogonal to the dominant normal axis
    u = np.where(ax == 0, p[:, 2], p[:, 0])
    v = np.where(ax == 1, p[:, 2], p[:, 1])

    def sel(name):
        return tex == T[name]

    m = sel("plaster")
    if m.any():
        out[m] *= (0.94 + 0.08 * value_noise(q[m] * 3.0))[:, None]
    m = sel("ceiling")
    if m.any():
        out[m] *= (0.96 + 0.04 * value_noise(q[m] * 2.0))[:, None]
    m = sel("planks")
    if m.any():
        row = np.floor(p[m, 2] / 0.18)
        tone = 0.82 + 0.3 * _hash3(row, np.floor((p[m, 0] + row * 0.7) / 1.2), row * 0.0)
        grain = 0.93 + 0.07 * np.sin(p[m, 2] * 90 + 4 * value_noise(p[m] * 2.5))
        seam = np.where(np.abs(p[m, 2] / 0.18 - np.round(p[m, 2] / 0.18)) < 0.06, 0.7, 1.0)
        out[m] *= (tone * grain * seam)[:, None]
    m = sel("tile")
    if m.any():
        gu, gv = p[m, 0] / 0.3, p[m, 2] / 0.3
        grout = (np.abs(gu - np.round(gu)) < 0.05) | (np.abs(gv - np.round(gv)) < 0.05)
        tone = 0.92 + 0.08 * _hash3(np.floor(gu), np.floor(gv), 1.0)
        out[m] *= np.where(grout, 0.6, tone)[:, None]
    m = sel("wood")
    if m.any():
        g = np.sin((u[m] + v[m] * 0.15) * 55 + 5 * value_noise(q[m] * 3)) * 0.5 + 0.5
        out[m] *= (0.8 + 0.25 * g)[:, None]
    m = sel("fabric")
    if m.any():
        wv = (np.sin(u[m] * 140) * np.sin(v[m] * 140) > 0)
        out[m] *= (np.where(wv, 0.92, 1.04) * (0.9 + 0.15 * value_noise(q[m] * 8)))[:, None]
    m = sel("leather")
    if m.any():
        out[m] *= (0.85 + 0.25 * value_noise(q[m] * 25))[:, None]
    m = sel("metal")
    if m.any():
        out[m] *= (0.9 + 0.12 * value_noise(q[m] * np.array([40.0, 2.0, 40.0])))[:, None]
    m = sel("plastic") | sel("ceramic")
    if m.any():
        out[m] *= (0.97 + 0.05 * value_noise(q[m] * 4))[:, None]
    m = sel("glass") | sel("window") | sel("mirror")
    if m.any():
        streak = 0.9 + 0.15 * np.sin((u[m] + v[m]) * 12) ** 2
        out[m] *= streak[:, None]
    m = sel("marble")
    if m.any():
        vein = np.abs(np.sin(u[m] * 6 + v[m] * 3 + 6 * value_noise(q[m] * 2)))
        out[m] *= (0.75 + 0.3 * vein ** 0.3)[:, None]
    m = sel("wicker")
    if m.any():
        wv = (np.sin(u[m] * 90) + np.sin(v[m] * 90)) > 0
        out[m] *= np.where(wv, 1.05, 0.75)[:, None]
    m = sel("leaf")
    if m.any():
        out[m] *= (0.6 + 0.7 * value_noise(q[m] * 18))[:, None]
    m = sel("picture")
    if m.any():
        a = value_noise(q[m] * 6)
        b = value_noise(q[m] * 6 + 17.0)
        c = value_noise(q[m] * 3 + 5.0)
        out[m] = np.stack([0.5 + a, 0.5 + b, 0.5 + c], axis=1)
    m = sel("screen")
    if m.any():
        out[m] *= (0.8 + 0.4 * value_noise(q[m] * 5))[:, None]
    return out


class Renderer:
    """Ray-casting sensor for one static triangle soup.

    ``vertices`` [V, 3] world metres, ``triangles`` [T, 3], ``tri_instance`` [T] (instance id of
    each triangle), ``tri_colour`` [T, 3] albedo 0..1, ``tri_texture`` [T] texture codes.
    """

    def __init__(self, vertices, triangles, tri_instance, tri_colour, tri_texture):
        self.scene = o3d.t.geometry.RaycastingScene()
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(np.asarray(vertices, np.float32))
        mesh.triangle.indices = o3d.core.Tensor(np.asarray(triangles, np.int32))
        self.scene.add_triangles(mesh)
        self.tri_instance = np.asarray(tri_instance, np.int32)
        self.tri_colour = np.asarray(tri_colour, np.float64)
        self.tri_texture = np.asarray(tri_texture, np.int16)
        # texture phase per triangle (the instance id at build time): part of the surface's appearance,
        # kept apart from ``tri_instance`` (the instance buffer) so that buffer can be replaced alone
        self.tri_phase = self.tri_instance.copy()
        self.light_dir = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])

    @classmethod
    def from_house(cls, house) -> "Renderer":
        return cls(*house.mesh())

    def cast(self, origins: np.ndarray, dirs: np.ndarray) -> dict:
        """Cast rays [N, 3] origins, [N, 3] directions -> dict(t [N] (inf = miss), prim [N], normal [N, 3])."""
        rays = np.concatenate([origins, dirs], axis=1).astype(np.float32)
        ans = self.scene.cast_rays(o3d.core.Tensor(rays))
        t = ans["t_hit"].numpy().astype(np.float64)
        prim = ans["primitive_ids"].numpy().astype(np.int64)
        return {"t": t, "prim": prim, "normal": ans["primitive_normals"].numpy().astype(np.float64)}

    def render(self, c2w: np.ndarray, intr: Intrinsics, depth_range: tuple[float, float] = (0.0, np.inf),
               depth_noise_std: float = 0.0, rng: np.random.Generator | None = None) -> Frame:
        """Render the OpenCV RDF camera-to-world pose ``c2w`` [4, 4] with ``intr``."""
        f = self.render_lazy(c2w, intr, depth_range, depth_noise_std, rng)
        return Frame(rgb=f.rgb, depth=f.depth, instance=f.instance)

    def render_lazy(self, c2w: np.ndarray, intr: Intrinsics, depth_range: tuple[float, float] = (0.0, np.inf),
                    depth_noise_std: float = 0.0, rng: np.random.Generator | None = None) -> "LazyFrame":
        """As :meth:`render`, with the colour computed on first access of ``rgb`` (the same bytes): depth and
        instance ids come from the ray cast alone, the texture and shading are most of a frame's cost, and a
        navigating agent maps most frames from depth without looking at their colour."""
        c2w = np.asarray(c2w, np.float64)
        rays_cam = pixel_rays(intr).reshape(-1, 3)             # [HW, 3], z = 1
        dirs = rays_cam @ c2w[:3, :3].T                         # world directions, z-component 1 in camera
        origin = np.broadcast_to(c2w[:3, 3], dirs.shape)
        hit = self.cast(origin, dirs)
        t = hit["t"]
        ok = np.isfinite(t)
        H, W = intr.height, intr.width
        inst = np.full(H * W, -1, np.int32)
        if ok.any():
            inst[ok] = self.tri_instance[hit["prim"][ok]]
        depth = np.where(ok, t, 0.0)
        if depth_noise_std > 0:
            rng = rng or np.random.default_rng(0)
            depth = depth * (1.0 + depth_noise_std * rng.standard_normal(depth.shape))
        lo, hi = depth_range
        depth = np.where((depth >= lo) & (depth <= hi), depth, 0.0)
        return LazyFrame(lambda: self._colour(origin, dirs, hit, ok, H, W),
                         depth.astype(np.float32).reshape(H, W), inst.reshape(H, W))

    def _colour(self, origin: np.ndarray, dirs: np.ndarray, hit: dict, ok: np.ndarray, H: int, W: int) -> np.ndarray:
        """[H, W, 3] uint8 colour of the hits ``ok`` [HW] of rays ``origin`` / ``dirs`` [HW, 3]."""
        rgb = np.zeros((H * W, 3))
        if ok.any():
            t = hit["t"]
            prim = hit["prim"][ok]
            p = origin[ok] + dirs[ok] * t[ok, None]
            n = hit["normal"][ok]
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
            view = dirs[ok] / np.linalg.norm(dirs[ok], axis=1, keepdims=True)
            n = np.where((np.sum(n * view, axis=1) > 0)[:, None], -n, n)  # face the camera
            albedo = self.tri_colour[prim] * texture_factor(self.tri_texture[prim], p, n, self.tri_phase[prim])
            lam = np.abs(n @ self.light_dir)
            head = np.clip(-np.sum(n * view, axis=1), 0, 1)
            shade = 0.38 + 0.37 * lam + 0.3 * head
            atten = 1.0 / (1.0 + 0.04 * t[ok])                  # mild fall-off with distance
            col = albedo * (shade * atten)[:, None]
            tex = self.tri_texture[prim]
            glossy = (tex == T["metal"]) | (tex == T["ceramic"]) | (tex == T["glass"]) | (tex == T["leather"])
            spec = np.where(glossy, head ** 24 * 0.35, 0.0)
            rgb[ok] = col + spec[:, None]
        return (np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8).reshape(H, W, 3)


class LazyFrame:
    """A :class:`Frame` whose ``rgb`` [H, W, 3] uint8 is computed on first access (then kept)."""

    __slots__ = ("_colour", "_rgb", "depth", "instance")

    def __init__(self, colour, depth: np.ndarray, instance: np.ndarray):
        self._colour, self._rgb = colour, None
        self.depth = depth          # [H, W] float32 metres, 0 = invalid
        self.instance = instance    # [H, W] int32, -1 = no hit

    @property
    def rgb(self) -> np.ndarray:
        if self._rgb is None:
            self._rgb, self._colour = self._colour(), None
        return self._rgb
