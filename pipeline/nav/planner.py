"""Fast-marching planner (scikit-fmm) on the online map, with collision handling and stuck recovery.

Per step: the geodesic distance field from the goal cells over the traversable cells
(:func:`distance_field`, inside a window around the goal and the agent grown by ``crop_margin_m``,
the whole map when that window holds no path), then the short-term goal =
the traversable cell on a ring ``ring_min_cells``-``ring_max_cells`` out with the smallest
distance (or the nearest goal cell when the goal is inside the ring); turn toward it while the
heading error exceeds ``turn_tol_deg``, else move forward. With ``lookahead_m`` > 0 the short-term goal
is instead the farthest cell of the field's descent path within ``lookahead_m`` of the agent that it
sees along a straight segment of traversable cells (:meth:`FMMPlanner.lookahead_goal`): a ring 0.2-0.25 m
out turns the 8-neighbour path's steps into heading noise of about 13 deg, so the agent, with 30 deg turns
and a 15 deg tolerance, turns back and forth; a farther, visible aim point follows the path's direction.

The field is recomputed only when the agent's way can have changed (:meth:`FMMPlanner.needs_replan`):
a new goal, the agent outside the field, or a newly blocked cell on the current descent path
(within ``replan_lookahead_m``), so most steps cost one ring look-up and a short path trace. ``plan_ms`` records the time of every call.

Headings: yaw in degrees about +y, 0 looks along -z, positive turns left (pipeline.world.agent);
grid rows are z, columns x.
"""

from __future__ import annotations

import time

import numpy as np
import skfmm


def ring_offsets(r_min: float, r_max: float) -> np.ndarray:
    """[K, 2] (drow, dcol) of the cells with r_min <= distance <= r_max (cells)."""
    R = int(np.ceil(r_max))
    dr, dc = np.mgrid[-R:R + 1, -R:R + 1]
    d = np.hypot(dr, dc)
    m = (d >= r_min) & (d <= r_max)
    return np.stack([dr[m], dc[m]], 1)


def distance_field(traversable: np.ndarray, goal: np.ndarray, cell_m: float, narrow_m: float = 0.0) -> np.ndarray:
    """[Gz, Gx] float64 geodesic metres from the ``goal`` cells over ``traversable`` (goal cells count as
    traversable); inf where unreachable or beyond the narrow band ``narrow_m`` (0 = no band)."""
    goal = goal.astype(bool)
    trav = traversable | goal
    if not goal.any():
        return np.full(goal.shape, np.inf)
    phi = np.ma.MaskedArray(np.where(goal, -1.0, 1.0), mask=~trav)
    try:
        d = skfmm.distance(phi, dx=cell_m, narrow=float(narrow_m)) if narrow_m > 0 else skfmm.distance(phi, dx=cell_m)
    except ValueError:          # no zero contour (e.g. goal covers every traversable cell)
        out = np.where(goal, 0.0, np.inf)
        return out
    out = np.ma.filled(np.ma.masked_array(d, mask=np.ma.getmaskarray(d)).astype(np.float64), np.inf)
    out[out < 0] = 0.0
    out[goal] = 0.0
    out[~trav] = np.inf
    return out


def wrap_deg(a: float) -> float:
    """Angle in (-180, 180]."""
    a = (a + 180.0) % 360.0 - 180.0
    return 180.0 if a == -180.0 else a


def yaw_towards(x: float, z: float, tx: float, tz: float) -> float:
    """The yaw (deg) that looks from (x, z) at (tx, tz): heading (-sin y, -cos y) = direction."""
    return float(np.degrees(np.arctan2(-(tx - x), -(tz - z))))


def turn_action(error_deg: float) -> str:
    return "turn_left" if error_deg > 0 else "turn_right"


class FMMPlanner:
    """Plans one action at a time toward a goal cell set on a traversable grid (see module doc)."""

    def __init__(self, grid, cfg, forward_m: float = 0.25, turn_deg: float = 30.0):
        self.grid, self.cfg = grid, cfg
        self.forward_m, self.turn_deg = float(forward_m), float(turn_deg)
        self.ring = ring_offsets(float(cfg.ring_min_cells), float(cfg.ring_max_cells))
        self.goal: np.ndarray | None = None
        self.field: np.ndarray | None = None
        self.map_version = -1
        self._pending = np.zeros((0, 2), np.int64)   # blocked cells beyond the lookahead, checked again later
        self.n_fmm = 0
        self.plan_ms: list[float] = []
        self.fmm_ms: list[float] = []

    def set_goal(self, goal: np.ndarray) -> None:
        """New goal cells [Gz, Gx] bool; the next :meth:`act` computes a fresh field."""
        self.goal = goal.astype(bool)
        self.field = None
        self._pending = np.zeros((0, 2), np.int64)

    def agent_distance(self, x: float, z: float) -> float:
        if self.field is None:
            return np.inf
        r, c = self.grid.to_cell(x, z)
        return float(self.field[r, c]) if self.grid.inside(r, c) else np.inf

    def descent_path(self, r: int, c: int, max_cells: int) -> np.ndarray:
        """[K, 2] cells of the steepest descent of the field from cell (r, c) (8-neighbours), at most
        ``max_cells`` long, ending at a goal cell or a local minimum."""
        f = self.field
        H, W = f.shape
        out = [(r, c)]
        for _ in range(max_cells):
            r0, r1, c0, c1 = max(r - 1, 0), min(r + 2, H), max(c - 1, 0), min(c + 2, W)
            sub = f[r0:r1, c0:c1]
            k = int(np.argmin(sub))
            nr, nc = r0 + k // sub.shape[1], c0 + k % sub.shape[1]
            if not f[nr, nc] < f[r, c]:
                break
            r, c = nr, nc
            out.append((r, c))
            if f[r, c] <= 0:
                break
        return np.asarray(out, np.int64)

    def needs_replan(self, x: float, z: float, new_blocked: np.ndarray) -> bool:
        """Whether the field must be recomputed before the next action. Newly blocked cells farther from
        the goal than the agent cannot change its way down; the others matter when they lie on the
        current descent path from the agent (obstacles only lengthen paths, so an untouched shortest
        path stays shortest) within ``replan_lookahead_m`` (0 = the whole path); the cells not on it are
        kept and checked again on later steps (until they lie farther from the goal than the agent)."""
        if self.field is None:
            return True
        d = self.agent_distance(x, z)
        if not np.isfinite(d):
            return True
        cand = new_blocked
        if len(self._pending):
            cand = np.concatenate([self._pending, new_blocked]) if len(new_blocked) else self._pending
        if len(cand) == 0:
            return False
        cand = cand[self.field[cand[:, 0], cand[:, 1]] < d + self.grid.cell_m]
        if len(cand) == 0:
            self._pending = cand
            return False
        look = float(self.cfg.replan_lookahead_m)
        n = int(np.ceil((look if look > 0 else d + 1.0) / self.grid.cell_m)) + 2
        r, c = self.grid.to_cell(x, z)
        path = self.descent_path(int(r), int(c), n)
        W = self.field.shape[1]
        hit = np.isin(cand[:, 0] * W + cand[:, 1], path[:, 0] * W + path[:, 1])
        if hit.any():
            return True
        # keep them: the agent's descent path shifts as it moves (ring goals, heading tolerance)
        self._pending = cand
        return False

    def replan(self, traversable: np.ndarray, x: float, z: float) -> None:
        """Recompute the field inside the window around the goal cells and the agent grown by
        ``crop_margin_m``; the whole map when the agent cannot reach the goal inside that window."""
        t0 = time.perf_counter()
        r, c = self.grid.to_cell(x, z)
        gr, gc = np.nonzero(self.goal)
        m = int(np.ceil(float(self.cfg.crop_margin_m) / self.grid.cell_m))
        H, W = self.goal.shape
        r0, r1 = max(min(int(gr.min()) if len(gr) else r, r) - m, 0), min(max(int(gr.max()) if len(gr) else r, r) + m + 1, H)
        c0, c1 = max(min(int(gc.min()) if len(gc) else c, c) - m, 0), min(max(int(gc.max()) if len(gc) else c, c) + m + 1, W)
        f = np.full((H, W), np.inf)
        if (r1 - r0) * (c1 - c0) < H * W:
            f[r0:r1, c0:c1] = distance_field(traversable[r0:r1, c0:c1], self.goal[r0:r1, c0:c1], self.grid.cell_m)
        if not (self.grid.inside(r, c) and np.isfinite(f[r, c])):
            f = distance_field(traversable, self.goal, self.grid.cell_m)
        self.field = f
        self._pending = np.zeros((0, 2), np.int64)
        self.n_fmm += 1
        self.fmm_ms.append((time.perf_counter() - t0) * 1e3)

    def act(self, traversable_fn, x: float, z: float, yaw_deg: float, new_blocked: np.ndarray) -> str:
        """One action toward the goal: ``forward`` / ``turn_left`` / ``turn_right``, or ``reached``
        (within ``reach_m``) / ``unreachable`` (no traversable path). ``traversable_fn()`` returns the
        current traversable grid (called only when the field must be recomputed)."""
        t0 = time.perf_counter()
        try:
            if self.needs_replan(x, z, new_blocked):
                self.replan(traversable_fn(), x, z)
            d = self.agent_distance(x, z)
            if not np.isfinite(d):
                return "unreachable"
            if d <= float(self.cfg.reach_m):
                return "reached"
            tx, tz = self.short_term_goal(x, z, d)
            err = wrap_deg(yaw_towards(x, z, tx, tz) - yaw_deg)
            if abs(err) > float(self.cfg.turn_tol_deg):
                return turn_action(err)
            return "forward"
        finally:
            self.plan_ms.append((time.perf_counter() - t0) * 1e3)

    def short_term_goal(self, x: float, z: float, d_agent: float) -> tuple[float, float]:
        """World (x, z) of the ring cell with the smallest distance; the nearest goal cell when the goal
        lies within the ring."""
        r, c = self.grid.to_cell(x, z)
        rr, cc = r + self.ring[:, 0], c + self.ring[:, 1]
        ok = (rr >= 0) & (rr < self.grid.shape[0]) & (cc >= 0) & (cc < self.grid.shape[1])
        rr, cc = rr[ok], cc[ok]
        v = self.field[rr, cc]
        if d_agent <= float(self.cfg.ring_max_cells) * self.grid.cell_m * 1.5 or not np.isfinite(v).any():
            # close to the goal: aim at the nearest goal cell (geodesically nearest of those around)
            R = int(np.ceil(float(self.cfg.ring_max_cells) * 1.5)) + 1
            r0, c0 = max(r - R, 0), max(c - R, 0)
            sub = self.field[r0: r + R + 1, c0: c + R + 1]
            gsub = self.goal[r0: r + R + 1, c0: c + R + 1]
            if gsub.any():
                gr, gc = np.nonzero(gsub)
                k = int(np.argmin(np.hypot(gr + r0 - r, gc + c0 - c)))
                return tuple(map(float, self.grid.to_world(gr[k] + r0, gc[k] + c0)))
            if np.isfinite(sub).any():
                k = int(np.argmin(sub))
                i, j = np.unravel_index(k, sub.shape)
                return tuple(map(float, self.grid.to_world(i + r0, j + c0)))
        if float(self.cfg.lookahead_m) > 0:
            aim = self.lookahead_goal(int(r), int(c))
            if aim is not None:
                return tuple(map(float, self.grid.to_world(*aim)))
        k = int(np.argmin(v))
        return tuple(map(float, self.grid.to_world(rr[k], cc[k])))

    def lookahead_goal(self, r: int, c: int) -> tuple[int, int] | None:
        """The farthest cell (row, col) of the descent path from (r, c) that lies within ``lookahead_m``
        (straight line) and whose segment from (r, c) crosses only cells of finite field that were not
        blocked since the field was computed (:meth:`segment_clear`); None when no path cell beyond the
        agent's own is visible."""
        L = float(self.cfg.lookahead_m) / self.grid.cell_m                          # cells
        path = self.descent_path(r, c, int(np.ceil(L * 1.5)) + 2)                   # [K, 2]
        far = np.hypot(path[:, 0] - r, path[:, 1] - c) <= L
        for k in range(len(path) - 1, 0, -1):
            if far[k] and self.segment_clear(r, c, int(path[k, 0]), int(path[k, 1])):
                return int(path[k, 0]), int(path[k, 1])
        return None

    def segment_clear(self, r0: int, c0: int, r1: int, c1: int) -> bool:
        """Whether every cell the straight segment (r0, c0) -> (r1, c1) passes through (sampled every
        quarter cell) has a finite field value and is not among the cells blocked since the field was
        computed (the pending ones of :meth:`needs_replan`)."""
        n = int(np.ceil(4 * max(abs(r1 - r0), abs(c1 - c0)))) + 1
        t = np.linspace(0.0, 1.0, n)
        rr = np.rint(r0 + t * (r1 - r0)).astype(np.int64)
        cc = np.rint(c0 + t * (c1 - c0)).astype(np.int64)
        if not np.isfinite(self.field[rr, cc]).all():
            return False
        if len(self._pending):
            W = self.field.shape[1]
            if np.isin(rr * W + cc, self._pending[:, 0] * W + self._pending[:, 1]).any():
                return False
        return True


class StuckMonitor:
    """Counts consecutive blocked forward moves; after ``stuck_collisions`` of them it hands out a
    recovery manoeuvre (turn ``recovery_turn_deg``, then one forward; the side changes every third
    recovery: left x 3, right x 3, ...)."""

    def __init__(self, cfg, turn_deg: float):
        self.cfg, self.turn_deg = cfg, float(turn_deg)
        self.consecutive = 0
        self.n_recoveries = 0
        self._side = 0

    def record(self, action: str, collided: bool) -> list[str]:
        """Record the outcome of ``action``; returns the recovery actions to queue (usually none)."""
        if action != "forward":
            return []
        if not collided:
            self.consecutive = 0
            return []
        self.consecutive += 1
        if self.consecutive < int(self.cfg.stuck_collisions):
            return []
        self.consecutive = 0
        self.n_recoveries += 1
        turn = "turn_left" if (self._side // 3) % 2 == 0 else "turn_right"
        self._side += 1
        n = max(int(round(float(self.cfg.recovery_turn_deg) / self.turn_deg)), 1)
        return [turn] * n + ["forward"]
