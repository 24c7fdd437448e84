"""The navigation agent's obstacle / explored map (5 cm cells), from depth only.

It starts from the exploration: :func:`map_from_exploration` replays the explore artifact's depth
frames and recorded poses through the exploration's own mapper
(:class:`pipeline.world.explore.OccupancyMapper`, the same obstacle band and ray stride), so the
agent starts with the map the exploration built, never the house's navigable grid. Each
navigation step integrates one more depth frame (``nav.map.ray_stride``); a blocked forward move
marks a strip ahead of the agent as an obstacle (collision marking).

``blocked`` [Gz, Gx] = obstacle or collision cells dilated by the base radius plus ``plan_margin_m``
(clearance: a forward step up to ``turn_tol_deg`` off the planned direction should not clip a door
frame), kept up to date
incrementally (only the newly marked cells are stamped with the base disc), so a step costs the
new cells, not a full-map dilation.
"""

from __future__ import annotations

import copy

import numpy as np

from pipeline.camera import Intrinsics
from pipeline.world.agent import heading_vector
from pipeline.world.explore import OccupancyMapper
from pipeline.world.geometry import Grid, disk


def disc_offsets(radius_cells: float) -> np.ndarray:
    """[K, 2] (drow, dcol) of the cells of a disc of ``radius_cells``."""
    k = disk(radius_cells)
    h = k.shape[0] // 2
    r, c = np.nonzero(k)
    return np.stack([r - h, c - h], 1)


class NavMap:
    """Explored / occupied / collision grids [Gz, Gx] bool on ``grid`` and the dilated ``blocked`` grid."""

    def __init__(self, grid: Grid, mapper: OccupancyMapper, base_radius_m: float, cfg):
        self.grid, self.mapper, self.cfg = grid, mapper, cfg
        self.base_radius_m = float(base_radius_m)
        self.collision = np.zeros(grid.shape, bool)
        r = self.base_radius_m + float(cfg.plan_margin_m)          # planning radius: base + clearance
        self._disc = disc_offsets(r / grid.cell_m)
        self._disc_relaxed = disc_offsets(float(cfg.relaxed_radius_frac) * self.base_radius_m / grid.cell_m)
        self._free_disc = disc_offsets(self.base_radius_m / grid.cell_m + 1)
        self.blocked = np.zeros(grid.shape, bool)
        self.blocked_relaxed = np.zeros(grid.shape, bool)
        self._stamp(np.argwhere(self.mapper.occupied))
        self.version = 0          # bumped whenever ``blocked`` changes
        self._pending: list[np.ndarray] = []   # cells newly blocked since the last take_new_blocked()

    @property
    def explored(self) -> np.ndarray:
        return self.mapper.explored

    @property
    def occupied(self) -> np.ndarray:
        return self.mapper.occupied

    def _stamp(self, cells: np.ndarray) -> np.ndarray:
        """Dilate ``cells`` [N, 2] by the base disc into ``blocked``; returns the cells that became blocked."""
        if len(cells) == 0:
            return np.zeros((0, 2), np.int64)
        rr = (cells[:, None, 0] + self._disc_relaxed[None, :, 0]).ravel()
        cc = (cells[:, None, 1] + self._disc_relaxed[None, :, 1]).ravel()
        ok = (rr >= 0) & (rr < self.grid.shape[0]) & (cc >= 0) & (cc < self.grid.shape[1])
        self.blocked_relaxed[rr[ok], cc[ok]] = True
        rr = (cells[:, None, 0] + self._disc[None, :, 0]).ravel()
        cc = (cells[:, None, 1] + self._disc[None, :, 1]).ravel()
        ok = (rr >= 0) & (rr < self.grid.shape[0]) & (cc >= 0) & (cc < self.grid.shape[1])
        rr, cc = rr[ok], cc[ok]
        new = ~self.blocked[rr, cc]
        out = np.unique(np.stack([rr[new], cc[new]], 1), axis=0)
        self.blocked[rr, cc] = True
        return out

    def _window(self, x: float, z: float, reach_m: float) -> tuple[slice, slice]:
        r, c = self.grid.to_cell(x, z)
        h = int(np.ceil(reach_m / self.grid.cell_m)) + 2
        return (slice(max(int(r) - h, 0), min(int(r) + h + 1, self.grid.shape[0])),
                slice(max(int(c) - h, 0), min(int(c) + h + 1, self.grid.shape[1])))

    def update(self, depth: np.ndarray, c2w: np.ndarray, reach_m: float) -> None:
        """Integrate one depth frame [H, W] (metres) seen from the RDF camera-to-world ``c2w`` [4, 4];
        ``reach_m`` bounds where it can mark (the depth range's far end)."""
        x, z = float(c2w[0, 3]), float(c2w[2, 3])
        win = self._window(x, z, reach_m)
        before = self.mapper.occupied[win].copy()
        self.mapper.update(depth, c2w)
        self.mapper.mark_free_disc(x, z, self.base_radius_m)
        new = np.argwhere(self.mapper.occupied[win] & ~before)
        new += np.array([win[0].start, win[1].start])
        self._note(self._stamp(new))

    def _note(self, cells: np.ndarray) -> None:
        if len(cells):
            self._pending.append(cells)
            self.version += 1

    def take_new_blocked(self) -> np.ndarray:
        """[N, 2] cells that became blocked since the last call (the planner's replan test)."""
        out = np.concatenate(self._pending) if self._pending else np.zeros((0, 2), np.int64)
        self._pending = []
        return out

    def mark_collision(self, x: float, z: float, yaw_deg: float) -> None:
        """A forward move from (x, z) with heading ``yaw_deg`` was blocked: mark a strip
        ``collision_width_m`` wide just beyond the base radius ahead as an obstacle."""
        h = heading_vector(yaw_deg)
        side = np.array([-h[1], h[0]])
        d = self.base_radius_m + self.grid.cell_m
        w = float(self.cfg.collision_width_m) / 2
        s = np.linspace(-w, w, max(int(np.ceil(2 * w / (self.grid.cell_m / 2))), 1) + 1)
        px, pz = x + h[0] * d + side[0] * s, z + h[1] * d + side[1] * s
        r, c = self.grid.to_cell(px, pz)
        ok = self.grid.inside(r, c)
        cells = np.stack([r[ok], c[ok]], 1)
        self.collision[cells[:, 0], cells[:, 1]] = True
        self._note(self._stamp(cells))

    def forget_collisions(self) -> bool:
        """Drop every collision mark and rebuild ``blocked`` from the depth obstacles alone (the escape when
        the marks wall the agent in); False when there was nothing to drop."""
        if not self.collision.any():
            return False
        self.collision[:] = False
        self.blocked[:] = False
        self.blocked_relaxed[:] = False
        self._stamp(np.argwhere(self.mapper.occupied))
        self._pending = []
        self.version += 1
        return True

    def traversable(self, x: float, z: float, relaxed: bool = False) -> np.ndarray:
        """[Gz, Gx] bool: cells the planner may use (not blocked; unexplored ones count as free when
        ``unknown_traversable``), with the agent's own disc freed so it can leave a wall it touches.
        ``relaxed``: obstacles dilated by ``relaxed_radius_frac`` x the base radius only (the fallback
        when the full radius leaves no path, e.g. a noisy map closing a doorway or boxing the agent in)."""
        trav = ~(self.blocked_relaxed if relaxed else self.blocked)
        if not bool(self.cfg.unknown_traversable):
            trav &= self.mapper.explored
        r, c = self.grid.to_cell(x, z)
        rr, cc = r + self._free_disc[:, 0], c + self._free_disc[:, 1]
        ok = (rr >= 0) & (rr < self.grid.shape[0]) & (cc >= 0) & (cc < self.grid.shape[1])
        rr, cc = rr[ok], cc[ok]
        keep = ~(self.mapper.occupied[rr, cc] | self.collision[rr, cc])
        trav[rr[keep], cc[keep]] = True
        if self.grid.inside(r, c):
            trav[r, c] = True
        trav[0, :] = trav[-1, :] = trav[:, 0] = trav[:, -1] = False
        return trav

    def copy(self) -> "NavMap":
        return copy.deepcopy(self)


def mapper_for(grid: Grid, explore_cfg, floor_y: float, intr: Intrinsics, ray_stride: int | None = None) -> OccupancyMapper:
    """The exploration's mapper on ``grid`` (optionally with another ray stride)."""
    cfg = explore_cfg
    if ray_stride is not None and int(ray_stride) != int(explore_cfg.ray_stride):
        from omegaconf import OmegaConf

        d = OmegaConf.to_container(explore_cfg, resolve=True) if OmegaConf.is_config(explore_cfg) else dict(vars(explore_cfg))
        d["ray_stride"] = int(ray_stride)
        cfg = OmegaConf.create(d)
    return OccupancyMapper(grid, cfg, floor_y, intr)


def map_from_exploration(depth, c2w: np.ndarray, grid: Grid, explore_cfg, floor_y: float, intr: Intrinsics,
                         map_cfg, progress: bool = False) -> NavMap:
    """Replay the exploration's depth frames ``depth`` [F, H, W] (metres, a zarr array or numpy) from
    the recorded poses ``c2w`` [F, 4, 4] into a fresh :class:`NavMap` (explored / occupied exactly
    as the exploration's mapper built them when the poses are exact). Subsequent updates use
    ``map_cfg.ray_stride``."""
    from tqdm import tqdm

    mapper = mapper_for(grid, explore_cfg, floor_y, intr)
    for i in tqdm(range(len(c2w)), desc="navigate: map from exploration", disable=not progress, leave=False):
        if not np.isfinite(c2w[i]).all():
            continue
        mapper.update(np.asarray(depth[i], np.float32), c2w[i])
        mapper.mark_free_disc(float(c2w[i][0, 3]), float(c2w[i][2, 3]), float(explore_cfg.base_radius_m))
    step_mapper = mapper_for(grid, explore_cfg, floor_y, intr, int(map_cfg.ray_stride))
    step_mapper.explored, step_mapper.occupied = mapper.explored, mapper.occupied
    return NavMap(grid, step_mapper, float(explore_cfg.base_radius_m), map_cfg)
