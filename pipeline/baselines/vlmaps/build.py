"""Building the VLMaps top-down feature grid.

Frames and units
----------------
World frame: Habitat's (x right, y up, z backward; metres). The grid is a
top-down raster over the ground plane: row index ``iz`` follows world z,
column index ``ix`` follows world x, and ``origin_xz`` is the world (x, z) of
the centre of cell ``[0, 0]`` (the same convention as the explore
``map.zarr``). Heights are world y in metres.

Method (VLMaps' builder, with the features LagMemo gets)
--------------------------------------------------------
For every sampled pixel with valid depth: back-project into the world
(:func:`pipeline.camera.backproject`), keep it when its height above the
floor lies in ``[height_min_m, height_max_m]``, and fuse it into its cell:

* feature: running average of the pixel's mask feature, each sample weighted
  by ``alpha = exp(-r^2 / (2 sigma^2))`` with ``r`` the point's distance to
  the camera (VLMaps / ConceptFusion distance weighting; ``alpha = 1`` when
  ``distance_weighting`` is off). Pixels outside every mask carry no
  feature but still enter the RGB, height and obstacle maps.
* rgb and height: the colour of the highest point seen in the cell.
* obstacle: some point at least ``obstacle_min_height_m`` above the floor.

The weighted running average ``f <- (f w + alpha x) / (w + alpha)`` equals
``sum(alpha x) / sum(alpha)``; :class:`GridAccumulator` keeps the sums
(vectorised ``index_add``), :func:`reference_running_average` is the
per-point loop the tests compare it with.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np
import torch

from pipeline.camera import Intrinsics, backproject
from pipeline.errors import UserError


@dataclass
class VLMapGrid:
    """The fused grid. Arrays are indexed ``[iz, ix]``."""

    feature: np.ndarray   # [Gz, Gx, D] f32, weighted mean feature (0 where weight == 0)
    weight: np.ndarray    # [Gz, Gx] f32, sum of sample weights alpha
    rgb: np.ndarray       # [Gz, Gx, 3] u8, colour of the highest point
    obstacle: np.ndarray  # [Gz, Gx] bool
    height: np.ndarray    # [Gz, Gx] f32, world y of the highest point (NaN where unseen)
    origin_xz: tuple      # world (x, z) of the centre of cell [0, 0], metres
    cell_m: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.weight.shape


def grid_extent(origin_xz, shape, cell_m: float, new_cell_m: float, pad_m: float = 0.0) -> tuple[tuple[float, float], tuple[int, int]]:
    """Re-grid an extent (e.g. the explore map's) at ``new_cell_m``, padded by ``pad_m`` on every side.

    Returns (origin_xz of the new cell [0, 0] centre, (Gz, Gx)).
    """
    gz, gx = int(shape[0]), int(shape[1])
    lo = np.array([origin_xz[0] - cell_m / 2 - pad_m, origin_xz[1] - cell_m / 2 - pad_m])  # x, z lower edges
    hi = np.array([origin_xz[0] + (gx - 0.5) * cell_m + pad_m, origin_xz[1] + (gz - 0.5) * cell_m + pad_m])
    n = np.ceil((hi - lo) / new_cell_m - 1e-9).astype(int)
    return (float(lo[0] + new_cell_m / 2), float(lo[1] + new_cell_m / 2)), (int(n[1]), int(n[0]))


def world_to_cell(xz: np.ndarray, origin_xz, cell_m: float) -> np.ndarray:
    """World (x, z) [N, 2] -> integer cell indices (iz, ix) [N, 2] (nearest cell centre)."""
    xz = np.asarray(xz, dtype=np.float64)
    ix = np.floor((xz[:, 0] - origin_xz[0]) / cell_m + 0.5).astype(np.int64)
    iz = np.floor((xz[:, 1] - origin_xz[1]) / cell_m + 0.5).astype(np.int64)
    return np.stack([iz, ix], axis=-1)


def cell_to_world(izx: np.ndarray, origin_xz, cell_m: float) -> np.ndarray:
    """Cell indices (iz, ix) [N, 2] (may be fractional) -> world (x, z) [N, 2] of the cell centres."""
    izx = np.asarray(izx, dtype=np.float64)
    return np.stack([origin_xz[0] + izx[:, 1] * cell_m, origin_xz[1] + izx[:, 0] * cell_m], axis=-1)


def distance_weight(dist_m: np.ndarray, sigma_sq_m2: float, enabled: bool = True) -> np.ndarray:
    """VLMaps' per-sample weight ``exp(-r^2 / (2 sigma^2))`` for camera distances ``r`` (metres)."""
    d = np.asarray(dist_m, dtype=np.float64)
    if not enabled:
        return np.ones_like(d)
    return np.exp(-(d * d) / (2.0 * sigma_sq_m2))


@dataclass
class FramePoints:
    """Samples of one frame that fall inside the grid and the height band."""

    cell: np.ndarray      # [P] i64 flat cell index iz * Gx + ix
    y: np.ndarray         # [P] f64 world height
    rgb: np.ndarray       # [P, 3] u8
    label: np.ndarray     # [P] i64 mask label (-1 = no mask)
    alpha: np.ndarray     # [P] f64 fusion weight


def frame_points(depth: np.ndarray, rgb: np.ndarray, labels: np.ndarray, intr: Intrinsics, c2w: np.ndarray,
                 cfg, origin_xz, shape, floor_y: float) -> FramePoints:
    """Sample, back-project and bin one frame.

    ``depth`` [H, W] metres (0 invalid), ``rgb`` [H, W, 3] u8, ``labels`` [Hl, Wl]
    mask label map (any resolution; sampled at the matching pixel),
    ``c2w`` [4, 4] OpenCV RDF camera-to-world.
    """
    h, w = depth.shape
    s = max(int(cfg.pixel_stride), 1)
    vv, uu = np.meshgrid(np.arange(0, h, s), np.arange(0, w, s), indexing="ij")
    vv, uu = vv.ravel(), uu.ravel()                                    # [S]
    d = depth[vv, uu].astype(np.float64)
    valid = np.isfinite(d) & (d > 0) & (d >= cfg.depth_min_m) & (d <= cfg.depth_max_m)
    vv, uu = vv[valid], uu[valid]
    c2w = np.asarray(c2w, dtype=np.float64)
    pts = backproject(depth, intr, c2w)[vv, uu]                       # [P, 3] world
    dist = np.linalg.norm(pts - c2w[:3, 3], axis=-1)                   # [P] distance to the camera
    hgt = pts[:, 1] - floor_y
    keep = (hgt >= cfg.height_min_m) & (hgt <= cfg.height_max_m)
    izx = world_to_cell(pts[:, [0, 2]], origin_xz, cfg.cell_m)
    keep &= (izx[:, 0] >= 0) & (izx[:, 0] < shape[0]) & (izx[:, 1] >= 0) & (izx[:, 1] < shape[1])
    pts, izx, vv, uu, dist = pts[keep], izx[keep], vv[keep], uu[keep], dist[keep]
    hl, wl = labels.shape
    lv = np.minimum((vv * hl) // h, hl - 1)
    lu = np.minimum((uu * wl) // w, wl - 1)
    return FramePoints(
        cell=izx[:, 0] * shape[1] + izx[:, 1],
        y=pts[:, 1],
        rgb=rgb[vv, uu],
        label=labels[lv, lu].astype(np.int64),
        alpha=distance_weight(dist, cfg.distance_sigma_sq_m2, cfg.distance_weighting),
    )


class GridAccumulator:
    """Vectorised running-average fusion into a ``[Gz, Gx]`` grid of ``D``-dim features."""

    def __init__(self, shape: tuple[int, int], dim: int, origin_xz, cell_m: float, floor_y: float,
                 obstacle_min_height_m: float):
        self.shape = (int(shape[0]), int(shape[1]))
        n = self.shape[0] * self.shape[1]
        self.dim = int(dim)
        self.origin_xz = (float(origin_xz[0]), float(origin_xz[1]))
        self.cell_m = float(cell_m)
        self.floor_y = float(floor_y)
        self.obstacle_min_height_m = float(obstacle_min_height_m)
        self.sum_feat = torch.zeros(n, self.dim, dtype=torch.float32)   # [G, D] sum(alpha x)
        self.sum_w = torch.zeros(n, dtype=torch.float64)                # [G]
        self.top_y = np.full(n, -np.inf)                                # [G]
        self.rgb = np.zeros((n, 3), dtype=np.uint8)
        self.obstacle = np.zeros(n, dtype=bool)

    def add(self, cell: np.ndarray, y: np.ndarray, rgb: np.ndarray, feat: np.ndarray | None, alpha: np.ndarray) -> None:
        """Fuse samples: flat ``cell`` [P], world height ``y`` [P], ``rgb`` [P, 3] u8,
        ``feat`` [P, D] (rows of NaN or ``None`` = sample without feature), ``alpha`` [P]."""
        self.add_geometry(cell, y, rgb)
        if feat is not None:
            has = np.isfinite(feat).all(axis=1)
            self.add_features(np.asarray(cell)[has], feat[has], np.asarray(alpha)[has])

    def add_geometry(self, cell: np.ndarray, y: np.ndarray, rgb: np.ndarray) -> None:
        """Top-down colour and height (the highest point per cell) and obstacles, from samples [P]."""
        if len(cell) == 0:
            return
        cell = np.asarray(cell, dtype=np.int64)
        order = np.lexsort((y, cell))                 # by cell, then height ascending
        last = np.r_[cell[order][1:] != cell[order][:-1], True]
        top = order[last]
        higher = y[top] > self.top_y[cell[top]]
        self.top_y[cell[top][higher]] = y[top][higher]
        self.rgb[cell[top][higher]] = rgb[top][higher]
        self.obstacle[cell[y - self.floor_y >= self.obstacle_min_height_m]] = True

    def add_features(self, cell: np.ndarray, feat: np.ndarray, weight: np.ndarray) -> None:
        """Add ``weight`` [P] x ``feat`` [P, D] to the running sums of cells ``cell`` [P] (rows may repeat)."""
        if len(cell) == 0:
            return
        idx = torch.from_numpy(np.asarray(cell, dtype=np.int64))
        w = torch.from_numpy(np.asarray(weight, dtype=np.float32))
        self.sum_feat.index_add_(0, idx, torch.from_numpy(np.ascontiguousarray(feat, dtype=np.float32)) * w[:, None])
        self.sum_w.index_add_(0, idx, w.double())

    def finish(self) -> VLMapGrid:
        gz, gx = self.shape
        w = self.sum_w.numpy()
        feat = np.zeros((gz * gx, self.dim), dtype=np.float32)
        nz = w > 0
        feat[nz] = (self.sum_feat[torch.from_numpy(nz)].double() / self.sum_w[torch.from_numpy(nz)][:, None]).float().numpy()
        height = np.where(np.isfinite(self.top_y), self.top_y, np.nan).astype(np.float32)
        return VLMapGrid(
            feature=feat.reshape(gz, gx, self.dim),
            weight=w.astype(np.float32).reshape(gz, gx),
            rgb=self.rgb.reshape(gz, gx, 3),
            obstacle=self.obstacle.reshape(gz, gx),
            height=height.reshape(gz, gx),
            origin_xz=self.origin_xz,
            cell_m=self.cell_m,
        )


def reference_running_average(cell: np.ndarray, feat: np.ndarray, alpha: np.ndarray, n_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-point incremental weighted running average (VLMaps' update rule, done right).

    Returns (feature [n_cells, D], weight [n_cells]). Slow; for tests.
    """
    out = np.zeros((n_cells, feat.shape[1]), dtype=np.float64)
    w = np.zeros(n_cells, dtype=np.float64)
    for c, x, a in zip(cell, feat, alpha):
        out[c] = (out[c] * w[c] + a * x) / (w[c] + a)
        w[c] += a
    return out, w


@dataclass
class FrameObs:
    """One perceived frame: what :func:`build_grid` needs."""

    depth: np.ndarray     # [H, W] metres (0 = invalid)
    rgb: np.ndarray       # [H, W, 3] u8
    labels: np.ndarray    # [Hl, Wl] i16 mask labels (-1 = none)
    features: np.ndarray  # [M, D] feature of label m in row m (rows for missing labels: NaN)
    c2w: np.ndarray       # [4, 4] OpenCV RDF camera-to-world


def build_grid(frames: Iterable[FrameObs], intr: Intrinsics, cfg, origin_xz, shape, floor_y: float, dim: int,
               n_frames: int | None = None, progress: bool = False) -> VLMapGrid:
    """Fuse ``frames`` into a :class:`VLMapGrid` of ``shape`` (Gz, Gx) at ``cfg.cell_m``, cell [0, 0] centred at ``origin_xz``."""
    from tqdm import tqdm

    if cfg.cell_m <= 0 or shape[0] <= 0 or shape[1] <= 0:
        raise UserError(f"baseline: grid of shape {tuple(shape)} at cell_m={cfg.cell_m} is empty; set baseline.cell_m > 0")
    acc = GridAccumulator(shape, dim, origin_xz, cfg.cell_m, floor_y, cfg.obstacle_min_height_m)
    for fr in tqdm(frames, total=n_frames, desc="vlmaps: fuse", disable=not progress):
        pts = frame_points(fr.depth, fr.rgb, fr.labels, intr, fr.c2w, cfg, origin_xz, shape, floor_y)
        acc.add_geometry(pts.cell, pts.y, pts.rgb)
        # Features: a pixel's feature is its mask's, so sum the weights per (cell, mask) pair first and
        # add each pair's feature once (same sums as per pixel, far fewer D-dim rows).
        m = len(fr.features)
        ok = (pts.label >= 0) & (pts.label < m)
        if ok.any():
            key = pts.cell[ok] * m + pts.label[ok]
            uk, inv = np.unique(key, return_inverse=True)
            w = np.bincount(inv, weights=pts.alpha[ok])
            cell_u, lab_u = uk // m, uk % m
            feat_u = fr.features[lab_u]
            has = np.isfinite(feat_u).all(axis=1)
            acc.add_features(cell_u[has], feat_u[has], w[has])
    return acc.finish()


__all__ = [
    "VLMapGrid", "GridAccumulator", "FrameObs", "FramePoints", "build_grid", "frame_points", "grid_extent",
    "world_to_cell", "cell_to_world", "distance_weight", "reference_running_average",
]
