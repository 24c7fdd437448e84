"""Frontier-based exploration of a procedural house.

The agent builds a 2D occupancy grid (``ExploreConfig.cell_m`` cells on the house grid) from
its depth frames: every depth pixel (subsampled by ``ray_stride``) whose world point lies at
most ``obstacle_max_m`` above the floor marks the ground cells under the ray as explored, and
the hit cell as occupied when the point lies in the obstacle band
[``obstacle_min_m``, ``obstacle_max_m``]. Frontiers are explored free cells next to unexplored
ones. The agent travels to the nearest frontier cluster by geodesic distance, computed with the
fast marching method (scikit-fmm) over the cells not within ``base_radius_m`` of a known
obstacle (unknown space counts as traversable), and stops when no reachable frontier is left
or the step budget is spent. Every step records one frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import skfmm
from numba import njit
from scipy import ndimage
from tqdm import tqdm

from pipeline.camera import Intrinsics, c2w_to_habitat, habitat_to_c2w, pixel_rays, quat_to_rot, rot_to_quat
from pipeline.errors import UserError
from pipeline.world.agent import Agent, AgentState, heading_vector, yaw_pitch_rotation
from pipeline.world.config import ExploreConfig, SceneConfig
from pipeline.world.geometry import Grid, disk
from pipeline.world.house import House
from pipeline.world.render import Renderer, camera_intrinsics


@njit(cache=True, error_model="numpy")
def _carve(explored, origin_x, origin_z, cell_m, ox, oz, qx, qz, s):  # pragma: no cover (compiled)
    """Mark ``explored`` [Gz, Gx] at the points ``o + (q_i - o) * s_j`` of every ray i and sample j (the ground
    segments from the camera ``(ox, oz)`` to the ray ends ``(qx, qz)`` [N], at fractions ``s`` [n]), with the
    arithmetic of :meth:`Grid.to_cell`, so the marked cells are those of the array version."""
    H, W = explored.shape
    for i in range(qx.shape[0]):
        dx, dz = qx[i] - ox, qz[i] - oz
        for j in range(s.shape[0]):
            c = int(np.floor((ox + dx * s[j] - origin_x) / cell_m + 0.5))
            r = int(np.floor((oz + dz * s[j] - origin_z) / cell_m + 0.5))
            if 0 <= r < H and 0 <= c < W:
                explored[r, c] = True


def carve_reference(explored, grid: Grid, ox: float, oz: float, qx, qz, s) -> None:
    """Plain-NumPy :func:`_carve` (the reference the tests compare it with)."""
    xs = ox + (np.asarray(qx)[:, None] - ox) * s[None, :]
    zs = oz + (np.asarray(qz)[:, None] - oz) * s[None, :]
    r, c = grid.to_cell(xs.ravel(), zs.ravel())
    ok = grid.inside(r, c)
    explored[r[ok], c[ok]] = True


class OccupancyMapper:
    """Explored / occupied ground grids built from depth frames (all arrays [Gz, Gx] bool)."""

    def __init__(self, grid: Grid, cfg: ExploreConfig, floor_y: float, intr: Intrinsics):
        self.grid, self.cfg, self.floor_y = grid, cfg, floor_y
        self.explored = np.zeros(grid.shape, bool)
        self.occupied = np.zeros(grid.shape, bool)
        s = max(int(cfg.ray_stride), 1)
        self.rays = pixel_rays(intr)[::s, ::s].reshape(-1, 3)  # [R, 3] camera rays with z = 1
        self.stride = s

    def _mark(self, arr: np.ndarray, x: np.ndarray, z: np.ndarray) -> None:
        r, c = self.grid.to_cell(x, z)
        ok = self.grid.inside(r, c)
        arr[r[ok], c[ok]] = True

    def update(self, depth: np.ndarray, c2w: np.ndarray) -> None:
        """Integrate one depth frame [H, W] (metres, 0 = invalid) seen from RDF camera-to-world ``c2w``."""
        d = np.asarray(depth, np.float64)[:: self.stride, :: self.stride].reshape(-1)
        ok = d > 0
        if not ok.any():
            return
        p = (self.rays[ok] * d[ok, None]) @ c2w[:3, :3].T + c2w[:3, 3]  # [N, 3] world points
        h = p[:, 1] - self.floor_y
        low = h <= self.cfg.obstacle_max_m
        obst = low & (h >= self.cfg.obstacle_min_m)
        self._mark(self.occupied, p[obst, 0], p[obst, 2])
        # carve explored ground under the rays that end low enough (floor or obstacle hits)
        o = c2w[:3, 3]
        q = p[low]
        if len(q):
            seg = np.hypot(q[:, 0] - o[0], q[:, 2] - o[2])
            n = int(np.ceil(seg.max() / self.grid.cell_m)) + 1
            g = self.grid
            _carve(self.explored, float(g.origin_x), float(g.origin_z), float(g.cell_m), float(o[0]), float(o[2]),
                   np.ascontiguousarray(q[:, 0]), np.ascontiguousarray(q[:, 2]), np.linspace(0.0, 1.0, n))

    def mark_free_disc(self, x: float, z: float, radius_m: float) -> None:
        """The ground under the agent is known to be free."""
        r, c = self.grid.to_cell(x, z)
        k = disk(radius_m / self.grid.cell_m)
        rr = k.shape[0] // 2
        r0, c0 = r - rr, c - rr
        sl = (slice(max(r0, 0), r0 + k.shape[0]), slice(max(c0, 0), c0 + k.shape[1]))
        sub = k[sl[0].start - r0: sl[0].stop - r0, sl[1].start - c0: sl[1].stop - c0]
        self.explored[sl][sub[: self.explored[sl].shape[0], : self.explored[sl].shape[1]]] = True

    @property
    def free(self) -> np.ndarray:
        return self.explored & ~self.occupied


def frontier_cells(explored: np.ndarray, occupied: np.ndarray) -> np.ndarray:
    """[Gz, Gx] bool: explored free cells with at least one unexplored 4-neighbour."""
    free = explored & ~occupied
    unknown = ~explored
    nb = np.zeros_like(unknown)
    nb[1:] |= unknown[:-1]
    nb[:-1] |= unknown[1:]
    nb[:, 1:] |= unknown[:, :-1]
    nb[:, :-1] |= unknown[:, 1:]
    return free & nb


def geodesic_distance(traversable: np.ndarray, sources: np.ndarray, cell_m: float) -> np.ndarray:
    """Fast-marching distance (metres) from the ``sources`` cells over ``traversable`` [Gz, Gx];
    unreachable cells are inf."""
    phi = np.where(sources, -1.0, 1.0)
    if not (sources & traversable).any():
        return np.full(traversable.shape, np.inf)
    phi = np.ma.MaskedArray(phi, mask=~(traversable | sources))
    try:
        d = skfmm.distance(phi, dx=cell_m)
    except ValueError:  # no zero contour reachable
        return np.full(traversable.shape, np.inf)
    out = np.ma.filled(d.astype(np.float64), np.inf)
    out[sources] = 0.0
    return out


@dataclass
class ExploreResult:
    rgb: np.ndarray               # [F, H, W, 3] uint8
    depth: np.ndarray             # [F, H, W] float16 metres (0 = invalid)
    instance: np.ndarray          # [F, H, W] int32
    c2w: np.ndarray               # [F, 4, 4] float64 recorded OpenCV RDF camera-to-world (with drift, if any)
    c2w_true: np.ndarray          # [F, 4, 4] float64 true poses
    actions: list[str]
    intrinsics: Intrinsics
    explored: np.ndarray          # [Gz, Gx] bool
    occupied_sensed: np.ndarray   # [Gz, Gx] bool
    navigable: np.ndarray         # [Gz, Gx] bool (true navigability for the agent radius)
    path_xz: np.ndarray           # [F, 2] true agent ground positions
    collisions: int
    stop_reason: str
    stats: dict = field(default_factory=dict)

    @property
    def coverage(self) -> float:
        """Fraction of the navigable floor that the agent saw."""
        n = int(self.navigable.sum())
        return float((self.explored & self.navigable).sum() / max(n, 1))


def pick_start(house: House, navigable: np.ndarray, rng: np.random.Generator) -> AgentState:
    """Navigable cell closest to the centre of the largest room, random yaw multiple of 30 deg."""
    room = max(house.rooms, key=lambda r: r.area)
    rows, cols = np.nonzero(navigable & (house.room_map == room.index))
    if len(rows) == 0:
        rows, cols = np.nonzero(navigable)
    if len(rows) == 0:
        raise UserError(f"scene seed {house.seed}: the generated house has no navigable floor; try another scene.seed")
    x, z = house.grid.to_world(rows, cols)
    cx, cz = room.center
    i = int(np.argmin((x - cx) ** 2 + (z - cz) ** 2))
    return AgentState(float(x[i]), float(z[i]), float(30 * rng.integers(12)), 0.0)


class FrontierExplorer:
    """Chooses actions; call :meth:`act` with the current map and agent state."""

    def __init__(self, grid: Grid, cfg: ExploreConfig):
        self.grid, self.cfg = grid, cfg
        self.goal: tuple[int, int] | None = None
        self.field: np.ndarray | None = None
        self.traversable: np.ndarray | None = None
        self.blacklist = np.zeros(grid.shape, bool)
        self.since_plan = 0
        self.r_cells = cfg.base_radius_m / grid.cell_m

    def _traversable(self, mapper: OccupancyMapper, state: AgentState, radius_cells: float) -> np.ndarray:
        blocked = ndimage.binary_dilation(mapper.occupied, structure=disk(radius_cells)) if radius_cells > 0 \
            else mapper.occupied.copy()
        trav = ~blocked
        # never mask the agent itself: free a disc slightly larger than the base so that it can
        # leave a spot next to an obstacle it is touching
        r, c = self.grid.to_cell(state.x, state.z)
        k = disk(radius_cells + 1)
        h = k.shape[0] // 2
        r0, c0 = r - h, c - h
        rs, cs = slice(max(r0, 0), min(r0 + k.shape[0], trav.shape[0])), slice(max(c0, 0), min(c0 + k.shape[1], trav.shape[1]))
        sub = k[rs.start - r0: rs.stop - r0, cs.start - c0: cs.stop - c0]
        trav[rs, cs] |= sub & ~mapper.occupied[rs, cs]
        trav[r, c] = True
        trav[0, :] = trav[-1, :] = trav[:, 0] = trav[:, -1] = False
        return trav

    def plan(self, mapper: OccupancyMapper, state: AgentState) -> bool:
        """Pick the nearest reachable frontier cluster; returns False when none is left.

        Plans with the full base radius first and, when no frontier is reachable that way
        (e.g. a sensed obstacle closes a doorway in the map), once more with
        ``fallback_radius_frac`` of it (0 = no second try).
        """
        self.since_plan = 0
        radii = (self.r_cells,) if self.cfg.fallback_radius_frac <= 0 else \
            (self.r_cells, self.r_cells * self.cfg.fallback_radius_frac)
        for radius in radii:
            if self._plan(mapper, state, radius):
                return True
        self.goal, self.field = None, None
        return False

    def _plan(self, mapper: OccupancyMapper, state: AgentState, radius_cells: float) -> bool:
        trav = self._traversable(mapper, state, radius_cells)
        self.traversable = trav
        front = frontier_cells(mapper.explored, mapper.occupied) & trav & ~self.blacklist
        lab, n = ndimage.label(front, structure=np.ones((3, 3), bool))
        if n == 0:
            return False
        sizes = np.bincount(lab.ravel(), minlength=n + 1)
        keep = sizes >= self.cfg.min_frontier_cells
        keep[0] = False
        front = keep[lab]
        if not front.any():
            return False
        src = np.zeros(self.grid.shape, bool)
        r, c = self.grid.to_cell(state.x, state.z)
        src[r, c] = True
        d_agent = geodesic_distance(trav, src, self.grid.cell_m)
        cand = np.where(front, d_agent, np.inf)
        # frontiers right under the agent are revealed by moving on: prefer ones a little away
        cand = np.where(cand < 0.5, cand + 3.0, cand)
        i = int(np.argmin(cand))
        if not np.isfinite(cand.flat[i]):
            return False
        self.goal = np.unravel_index(i, self.grid.shape)
        g = np.zeros(self.grid.shape, bool)
        g[self.goal] = True
        self.field = geodesic_distance(trav, g, self.grid.cell_m)
        return True

    def _value(self, x: float, z: float) -> float:
        r, c = self.grid.to_cell(x, z)
        if not self.grid.inside(r, c):
            return np.inf
        return float(self.field[r, c])

    def _blacklist_goal(self) -> None:
        if self.goal is None:
            return
        rr = int(np.ceil(0.5 / self.grid.cell_m))
        r, c = self.goal
        self.blacklist[max(r - rr, 0): r + rr + 1, max(c - rr, 0): c + rr + 1] = True
        self.goal, self.field = None, None

    def act(self, mapper: OccupancyMapper, state: AgentState) -> str | None:
        """Next action, or None when exploration is finished."""
        for _ in range(6):
            if self.goal is None or self.since_plan >= self.cfg.replan_every:
                if not self.plan(mapper, state):
                    return None
            self.since_plan += 1
            here = self._value(state.x, state.z)
            if here <= self.cfg.goal_reached_m:
                self._blacklist_goal()
                continue
            best_k, best_v = 0, np.inf
            n_head = int(round(360.0 / self.cfg.turn_deg))
            for k in sorted(range(n_head), key=lambda k: min(k, n_head - k)):
                h = heading_vector(state.yaw_deg + k * self.cfg.turn_deg)
                v = max(self._value(state.x + h[0] * f * self.cfg.forward_m, state.z + h[1] * f * self.cfg.forward_m)
                        for f in (0.5, 1.0))
                if v < best_v - 1e-6:
                    best_k, best_v = k, v
            if not np.isfinite(best_v) or best_v >= here - 0.02:
                self._blacklist_goal()
                continue
            if best_k == 0:
                return "forward"
            return "turn_left" if best_k <= n_head // 2 else "turn_right"
        return "turn_left"


def explore_house(house: House, scene: SceneConfig, cfg: ExploreConfig, progress: bool = True) -> ExploreResult:
    """Run frontier exploration in ``house`` and render every step (see module docs)."""
    cam = scene.camera
    if abs(float(cfg.cell_m) - house.grid.cell_m) > 1e-9:
        raise UserError(f"explore.cell_m={cfg.cell_m}: procedural houses are mapped on their own "
                        f"{house.grid.cell_m} m grid; leave explore.cell_m at {house.grid.cell_m} "
                        f"(it only changes the grid of GOAT-Core recordings)")
    intr = camera_intrinsics(cam)
    renderer = Renderer.from_house(house)
    rng = np.random.default_rng(cfg.seed)
    noise_rng = np.random.default_rng(cfg.seed + 1)
    nav = house.navigable(cfg.base_radius_m)
    state = pick_start(house, nav, rng)
    agent = Agent(state, nav, house.grid, cfg.forward_m, cfg.turn_deg, cfg.look_deg)
    mapper = OccupancyMapper(house.grid, cfg, house.floor_y, intr)
    explorer = FrontierExplorer(house.grid, cfg)

    rgbs, depths, insts, poses, actions, path = [], [], [], [], [], []

    def observe(action: str) -> None:
        c2w = state.c2w(cam.height_m, house.floor_y)
        fr = renderer.render(c2w, intr, (cam.depth_min, cam.depth_max), cam.depth_noise_std, noise_rng)
        mapper.update(fr.depth, c2w)
        mapper.mark_free_disc(state.x, state.z, cfg.base_radius_m)
        rgbs.append(fr.rgb)
        depths.append(fr.depth.astype(np.float16))
        insts.append(fr.instance)
        poses.append(c2w)
        actions.append(action)
        path.append((state.x, state.z))

    observe("start")
    queue = ["turn_left"] * int(round(360.0 / cfg.turn_deg)) if cfg.initial_spin else []
    collisions, steps, reason = 0, 0, "budget"
    bar = tqdm(total=cfg.max_steps, desc="explore", disable=not progress, leave=False)
    while steps < cfg.max_steps:
        if queue:
            action = queue.pop(0)
        else:
            prev_goal = explorer.goal
            action = explorer.act(mapper, state)
            if action is None:
                reason = "no frontier left"
                break
            if cfg.spin_at_goal and prev_goal is not None and explorer.goal is not None and explorer.goal != prev_goal:
                queue = ["turn_left"] * (int(round(360.0 / cfg.turn_deg)) - 1)
        collided = agent.step(action)
        if collided:
            collisions += 1
            h = heading_vector(state.yaw_deg)
            ahead = (state.x + h[0] * (cfg.base_radius_m + house.grid.cell_m), state.z + h[1] * (cfg.base_radius_m + house.grid.cell_m))
            r, c = house.grid.to_cell(*ahead)
            if house.grid.inside(r, c):
                mapper.occupied[r, c] = True
            explorer.goal = None
        observe(action)
        steps += 1
        bar.update(1)
        if steps % 25 == 0:
            bar.set_postfix(coverage=f"{float((mapper.explored & nav).sum() / max(nav.sum(), 1)):.2f}")
    bar.close()

    c2w_true = np.stack(poses)
    c2w_rec = _apply_drift(c2w_true, actions, cfg, np.random.default_rng(cfg.seed + 2))
    return ExploreResult(
        rgb=np.stack(rgbs), depth=np.stack(depths), instance=np.stack(insts), c2w=c2w_rec, c2w_true=c2w_true,
        actions=actions, intrinsics=intr, explored=mapper.explored.copy(), occupied_sensed=mapper.occupied.copy(),
        navigable=nav, path_xz=np.asarray(path, np.float64), collisions=collisions, stop_reason=reason,
        stats={"steps": steps, "base_radius_m": float(cfg.base_radius_m)},
    )


def _apply_drift(c2w: np.ndarray, actions: list[str], cfg: ExploreConfig, rng: np.random.Generator) -> np.ndarray:
    """Odometry drift: a random walk in ground position and yaw, growing with every step."""
    if cfg.odometry_drift_m <= 0 and cfg.odometry_drift_deg <= 0:
        return c2w.copy()
    out = c2w.copy()
    dx = np.cumsum(rng.normal(0, cfg.odometry_drift_m, (len(c2w), 2)), axis=0)
    dyaw = np.cumsum(rng.normal(0, cfg.odometry_drift_deg, len(c2w)))
    dx[0], dyaw[0] = 0.0, 0.0
    q, p = c2w_to_habitat(c2w)
    for i in range(len(c2w)):
        rot = yaw_pitch_rotation(dyaw[i], 0.0)
        r = rot @ quat_to_rot(q[i])
        pos = p[i] + np.array([dx[i, 0], 0.0, dx[i, 1]])
        out[i] = habitat_to_c2w(rot_to_quat(r), pos)
    return out


def explore_outputs(house: House, result: ExploreResult, scene: SceneConfig) -> dict:
    """Everything the ``explore`` artifact holds, as arrays / Arrow tables / attrs (docs/architecture.md).

    Returns ``{"frames": {..}, "map": {..}, "map_attrs": {..}, "trajectory": pa.Table,
    "instances": pa.Table, "attrs": {..}, "topdown": [H, W, 3] uint8}``.
    """
    from pipeline.world.tables import instances_table, trajectory_table
    from pipeline.world.topdown import topdown_image

    g = house.grid
    map_attrs = {
        **g.to_dict(),
        "rooms": [{"index": r.index, "name": r.name, "type": r.type, "rect_xz": [r.x0, r.z0, r.x1, r.z1]}
                  for r in house.rooms],
        "doors": [{"x": d.x, "z": d.z, "along": d.along, "rooms": list(d.rooms), "width": d.width} for d in house.doors],
        "agent_radius_m": float(result.stats.get("base_radius_m", 0.0)),
    }
    return {
        "frames": {"rgb": result.rgb, "depth": result.depth, "instance": result.instance},
        "map": {"navigable": result.navigable, "seen": result.explored, "occupied": house.obstacle_map,
                "occupied_sensed": result.occupied_sensed, "room": house.room_map},
        "map_attrs": map_attrs,
        "trajectory": trajectory_table(result.c2w, result.actions),
        "instances": instances_table(house.instances_table()),
        "attrs": {
            "intrinsics": result.intrinsics.to_dict(),
            "depth_range": [float(scene.camera.depth_min), float(scene.camera.depth_max)],
            "source": "procedural",
            "floor_y": float(house.floor_y),
            "camera_height_m": float(scene.camera.height_m),
            "n_frames": int(len(result.actions)),
            "coverage": result.coverage,
            "collisions": int(result.collisions),
            "stop_reason": result.stop_reason,
            "floor_area_m2": house.floor_area,
            "n_rooms": len(house.rooms),
            "n_instances": len(house.instances),
            "seed": int(house.seed),
        },
        "topdown": topdown_image(g, house.room_map, house.obstacle_map, result.explored, result.path_xz),
    }



def recording_outputs(rec, scene: SceneConfig, cfg: ExploreConfig) -> dict:
    """The ``explore`` artifact of a GOAT-Core recording (:class:`pipeline.world.goat_core.Recording`).

    The map is built from the recording's own depth with :class:`OccupancyMapper` on a grid
    around the camera path; ``navigable`` = explored cells farther than the base radius from
    sensed obstacles; ``floor_y`` = median camera height minus ``scene.camera.height_m``.
    """
    from pipeline.world.tables import trajectory_table
    from pipeline.world.topdown import topdown_image

    pos = rec.c2w[:, :3, 3]
    floor_y = float(np.median(pos[:, 1]) - scene.camera.height_m)
    reach = float(scene.camera.depth_max) + 0.5
    lo = pos[:, [0, 2]].min(0) - reach
    hi = pos[:, [0, 2]].max(0) + reach
    cell = float(cfg.cell_m)
    shape = (int(np.ceil((hi[1] - lo[1]) / cell)) + 1, int(np.ceil((hi[0] - lo[0]) / cell)) + 1)
    grid = Grid(float(lo[0]), float(lo[1]), cell, shape)
    mapper = OccupancyMapper(grid, cfg, floor_y, rec.intrinsics)
    for d, c2w in zip(rec.depth, rec.c2w):
        mapper.update(d, c2w)
    nav = mapper.explored & ~ndimage.binary_dilation(mapper.occupied, structure=disk(cfg.base_radius_m / cell))
    room = np.where(mapper.explored, 0, -1).astype(np.int16)
    return {
        "frames": {"rgb": rec.rgb, "depth": rec.depth.astype(np.float16)},
        "map": {"navigable": nav, "seen": mapper.explored.copy(), "occupied": mapper.occupied.copy(),
                "occupied_sensed": mapper.occupied.copy(), "room": room},
        "map_attrs": {**grid.to_dict(), "rooms": [], "doors": [], "agent_radius_m": float(cfg.base_radius_m)},
        "trajectory": trajectory_table(rec.c2w, ["recorded"] * len(rec.c2w)),
        "instances": None,
        "attrs": {
            "intrinsics": rec.intrinsics.to_dict(),
            "depth_range": [float(scene.camera.depth_min), float(scene.camera.depth_max)],
            "source": "goat_core",
            "floor_y": floor_y,
            "camera_height_m": float(scene.camera.height_m),
            "n_frames": int(len(rec.c2w)),
            "recording": str(rec.path),
            "frame_ids": [int(i) for i in rec.frame_ids],
        },
        "topdown": topdown_image(grid, room, mapper.occupied, mapper.explored, pos[:, [0, 2]]),
    }
