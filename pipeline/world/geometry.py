"""Primitive geometry of the procedural world: parts, triangle meshes and the 2D grid.

Every part is axis-aligned (objects are only rotated by multiples of 90 deg about y), described
by its bounding box ``lo``/``hi`` [3] in world metres (Habitat frame, y up). A ``box`` fills the
box, a ``cyl`` is a y-axis cylinder with an elliptical cross-section inscribed in it, a
``sphere`` an ellipsoid inscribed in it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Part:
    shape: str            # box | cyl | sphere
    lo: np.ndarray        # [3] world metres
    hi: np.ndarray        # [3]
    colour: np.ndarray    # [3] rgb 0..1
    texture: int          # index into catalogue.TEXTURES


def box_mesh(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box -> (vertices [8, 3], triangles [12, 3]) with outward winding."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    v = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], dtype=np.float64)
    t = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                  [3, 7, 6], [3, 6, 2], [0, 4, 7], [0, 7, 3], [1, 2, 6], [1, 6, 5]], dtype=np.int64)
    return v, t


def cylinder_mesh(lo: np.ndarray, hi: np.ndarray, segments: int = 14) -> tuple[np.ndarray, np.ndarray]:
    """Y-axis elliptic cylinder inscribed in the box -> (vertices [2S+2, 3], triangles [4S, 3])."""
    c = (np.asarray(lo) + np.asarray(hi)) / 2
    rx, rz = (hi[0] - lo[0]) / 2, (hi[2] - lo[2]) / 2
    a = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([c[0] + rx * np.cos(a), np.zeros_like(a), c[2] + rz * np.sin(a)], axis=1)
    bot, top = ring.copy(), ring.copy()
    bot[:, 1], top[:, 1] = lo[1], hi[1]
    v = np.concatenate([bot, top, [[c[0], lo[1], c[2]], [c[0], hi[1], c[2]]]])
    i = np.arange(segments)
    j = (i + 1) % segments
    s = segments
    side = np.concatenate([np.stack([i, s + j, j], 1), np.stack([i, s + i, s + j], 1)])
    caps = np.concatenate([np.stack([np.full(s, 2 * s), i, j], 1), np.stack([np.full(s, 2 * s + 1), s + j, s + i], 1)])
    return v, np.concatenate([side, caps]).astype(np.int64)


def sphere_mesh(lo: np.ndarray, hi: np.ndarray, n_lat: int = 7, n_lon: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Ellipsoid inscribed in the box (UV sphere) -> (vertices, triangles)."""
    c = (np.asarray(lo) + np.asarray(hi)) / 2
    r = (np.asarray(hi) - np.asarray(lo)) / 2
    th = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    ring = np.stack([np.sin(T) * np.cos(P), np.cos(T), np.sin(T) * np.sin(P)], -1).reshape(-1, 3)
    v = np.concatenate([[[0, 1, 0]], ring, [[0, -1, 0]]]) * r + c
    tris = []
    nl = n_lon
    for k in range(nl):
        tris.append([0, 1 + (k + 1) % nl, 1 + k])
    for i in range(n_lat - 2):
        for k in range(nl):
            a, b = 1 + i * nl + k, 1 + i * nl + (k + 1) % nl
            c2, d = a + nl, b + nl
            tris += [[a, b, d], [a, d, c2]]
    last = len(v) - 1
    base = 1 + (n_lat - 2) * nl
    for k in range(nl):
        tris.append([last, base + k, base + (k + 1) % nl])
    return v, np.asarray(tris, dtype=np.int64)


def part_mesh(p: Part) -> tuple[np.ndarray, np.ndarray]:
    if p.shape == "box":
        return box_mesh(p.lo, p.hi)
    if p.shape == "cyl":
        return cylinder_mesh(p.lo, p.hi)
    if p.shape == "sphere":
        return sphere_mesh(p.lo, p.hi)
    raise ValueError(f"unknown part shape {p.shape!r}")


@dataclass(frozen=True)
class Grid:
    """A 2D grid on the ground plane: cell [row, col] has its centre at world
    (x, z) = (origin_x + col * cell_m, origin_z + row * cell_m). Arrays are [Gz, Gx]."""

    origin_x: float
    origin_z: float
    cell_m: float
    shape: tuple[int, int]  # (Gz, Gx)

    def to_cell(self, x, z) -> tuple[np.ndarray, np.ndarray]:
        """World x, z (scalars or arrays) -> integer (row, col) of the containing cell (may be out of range)."""
        col = np.floor((np.asarray(x) - self.origin_x) / self.cell_m + 0.5).astype(np.int64)
        row = np.floor((np.asarray(z) - self.origin_z) / self.cell_m + 0.5).astype(np.int64)
        return row, col

    def to_world(self, row, col) -> tuple[np.ndarray, np.ndarray]:
        """Cell indices -> world (x, z) of the cell centres."""
        return self.origin_x + np.asarray(col) * self.cell_m, self.origin_z + np.asarray(row) * self.cell_m

    def inside(self, row, col) -> np.ndarray:
        row, col = np.asarray(row), np.asarray(col)
        return (row >= 0) & (row < self.shape[0]) & (col >= 0) & (col < self.shape[1])

    def rect_slices(self, x0: float, z0: float, x1: float, z1: float, conservative: bool = True) -> tuple[slice, slice]:
        """Slices of the cells touching (conservative) or with centres inside the rectangle."""
        c = self.cell_m
        if conservative:
            c0 = int(np.floor((x0 - self.origin_x) / c - 0.5)) + 1
            c1 = int(np.ceil((x1 - self.origin_x) / c + 0.5)) - 1
            r0 = int(np.floor((z0 - self.origin_z) / c - 0.5)) + 1
            r1 = int(np.ceil((z1 - self.origin_z) / c + 0.5)) - 1
        else:
            c0 = int(np.ceil((x0 - self.origin_x) / c))
            c1 = int(np.floor((x1 - self.origin_x) / c))
            r0 = int(np.ceil((z0 - self.origin_z) / c))
            r1 = int(np.floor((z1 - self.origin_z) / c))
        c0, r0 = max(c0, 0), max(r0, 0)
        c1, r1 = min(c1, self.shape[1] - 1), min(r1, self.shape[0] - 1)
        return slice(r0, max(r1 + 1, r0)), slice(c0, max(c1 + 1, c0))

    def to_dict(self) -> dict:
        return {"origin_xz": [self.origin_x, self.origin_z], "cell_m": self.cell_m, "shape": list(self.shape)}


def disk(radius_cells: float) -> np.ndarray:
    """Boolean disk structuring element of the given radius in cells."""
    r = int(np.ceil(radius_cells))
    y, x = np.mgrid[-r:r + 1, -r:r + 1]
    return (x * x + y * y) <= radius_cells * radius_cells + 1e-9
