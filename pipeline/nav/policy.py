"""Memory-guided search for one subtask (LagMemo's navigation policy) and its frontier fallback.

For the method's candidates (top-k for the query, in rank order; ground-plane x, z used):

1. goal cells = traversable cells within ``approach_m`` of the candidate (widened in 0.25 m steps up
   to ``approach_max_m`` when none is that close); drive there with the FMM planner until within
   ``scan_m`` of the candidate (or the goal cells are reached);
2. with verification: scan ``scan_turns`` x ``turn_deg`` in place and verify every scan frame
   (nothing else is verified while a candidate is tried); ``scan_decision=first`` takes the first
   passing frame (the scan stops there), ``best`` scans all and takes the best-scoring passing frame;
   project the taken frame's matched pixels through depth onto the map, drive to the traversable cells within
   ``stop_near_m`` of them, face the matched object, stop. Rejected: next candidate.
   Without verification (``lagmemo_noverify``): after driving, face the candidate and stop;
3. no candidate left (or none given, the ``frontier`` method): frontier exploration on the online
   map, verifying every ``frontier_verify_every``-th frame, until a frame is accepted or the
   step limit (``max_steps``), then a forced stop.

A subtask ends with STOP issued by the agent within the budget (``SubtaskOutcome.stopped``; also when
it gives up with nothing left to try: ``no_frontier``, ``no_candidates``) or with the budget spent
(outcome ``budget``, ``stopped`` False, no ``stop`` action logged): a forced end, which the primary and
strict scoring rules count as a failure. Every action (turns included) counts as a step; STOP does not.

The agent sees rendered RGB-D, its pose, the query and the candidates only (:class:`pipeline.nav.sim.AgentView`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from pipeline.nav.maps import NavMap, disc_offsets
from pipeline.nav.planner import FMMPlanner, StuckMonitor, turn_action, wrap_deg, yaw_towards
from pipeline.nav.verify import GoalQuery, Verifier, pixels_to_world
from pipeline.world.explore import frontier_cells, geodesic_distance


class _Budget(Exception):
    """The subtask's step limit is spent."""


@dataclass
class SubtaskOutcome:
    steps: int = 0
    path_m: float = 0.0
    outcome: str = ""                   # verified | first_candidate | budget | no_frontier | no_candidates
    stopped: bool = False               # the agent issued STOP within the budget (False: the budget was spent)
    candidates: list = field(default_factory=list)       # [[x, y, z], ...] in rank order
    tried: list = field(default_factory=list)            # ranks driven to
    scanned: list = field(default_factory=list)          # ranks scanned
    rejected: list = field(default_factory=list)         # ranks scanned and rejected
    unreachable: list = field(default_factory=list)      # ranks with no reachable approach cell
    accepted_rank: int = -1             # rank of the accepted candidate (0 = during frontier search)
    accepted_xz: list = field(default_factory=list)      # matched object centre [x, z] (empty: none)
    scan_points: list = field(default_factory=list)      # [[x, z], ...] where scans were made
    verify_calls: int = 0
    collisions: int = 0
    recoveries: int = 0
    log: list = field(default_factory=list)              # per step: (step, x, z, yaw, action, collided, phase)


class Navigator:
    """Runs subtasks for one agent and one map (kept across the subtasks of an episode)."""

    def __init__(self, agent, navmap: NavMap, nav_cfg, verifier: Verifier | None, turn_deg: float,
                 min_frontier_cells: int = 8):
        self.agent, self.map, self.cfg, self.verifier = agent, navmap, nav_cfg, verifier
        self.turn_deg = float(turn_deg)
        self.grid = navmap.grid
        self.planner = FMMPlanner(self.grid, nav_cfg.planner, float(getattr(agent, 'forward_m', 0.25)), self.turn_deg)
        self.reach_m = float(agent.depth_range[1]) + 0.5
        self.min_frontier_cells = int(min_frontier_cells)
        self.step_ms: list[float] = []

    # ------------------------------------------------------------------ primitives
    def observe_and_map(self):
        obs = self.agent.observe()
        self.map.update(obs.depth, obs.c2w, self.reach_m)
        return obs

    def _do(self, action: str, phase: str):
        o = self.out
        if o.steps >= int(self.cfg.max_steps):
            raise _Budget()
        x0, z0, yaw0 = self.agent.pose()
        res = self.agent.step(action)
        o.steps += 1
        o.path_m += res.moved_m
        if res.collided:
            o.collisions += 1
            x, z, _ = self.agent.pose()
            self.map.mark_collision(x, z, yaw0)
        obs = self.observe_and_map()
        rec = self.stuck.record(action, res.collided)
        if rec:
            o.recoveries += 1
            self.queue.extend(rec)
        x, z, yaw = self.agent.pose()
        o.log.append((o.steps, x, z, yaw, action, bool(res.collided), phase))
        return obs

    def _face(self, tx: float, tz: float, phase: str) -> None:
        for _ in range(int(np.ceil(180.0 / self.turn_deg)) + 1):
            x, z, yaw = self.agent.pose()
            err = wrap_deg(yaw_towards(x, z, tx, tz) - yaw)
            if abs(err) <= float(self.cfg.planner.turn_tol_deg) or np.hypot(tx - x, tz - z) < 1e-6:
                return
            self._do(turn_action(err), phase)

    def _cells_near(self, pts_xz: np.ndarray, radius_m: float) -> np.ndarray:
        """[Gz, Gx] bool: cells within ``radius_m`` of any of the points [N, 2]."""
        out = np.zeros(self.grid.shape, bool)
        r, c = self.grid.to_cell(pts_xz[:, 0], pts_xz[:, 1])
        cells = np.unique(np.stack([r, c], 1), axis=0)
        off = disc_offsets(radius_m / self.grid.cell_m)
        rr = (cells[:, None, 0] + off[None, :, 0]).ravel()
        cc = (cells[:, None, 1] + off[None, :, 1]).ravel()
        ok = (rr >= 0) & (rr < self.grid.shape[0]) & (cc >= 0) & (cc < self.grid.shape[1])
        out[rr[ok], cc[ok]] = True
        return out

    def _goal_near(self, pts_xz: np.ndarray, r0: float, r_max: float) -> np.ndarray | None:
        x, z, _ = self.agent.pose()
        trav = self.map.traversable(x, z)
        r = r0
        while r <= r_max + 1e-9:
            g = self._cells_near(pts_xz, r) & trav
            if g.any():
                return g
            r += 0.25
        return None

    def drive(self, goal: np.ndarray, phase: str, near=None, on_frame=None) -> str:
        """Drive toward ``goal`` cells: ``reached`` | ``near`` (``near(x, z)`` became true) |
        ``unreachable`` | ``verified`` (``on_frame(obs)`` returned True); raises _Budget when the step
        limit is spent. When the full base radius leaves no path, plans once more on the relaxed map."""
        self.planner.set_goal(goal)
        self.map.take_new_blocked()
        relaxed = False
        for _ in range(4 * int(self.cfg.max_steps) + 10):
            x, z, yaw = self.agent.pose()
            if near is not None and near(x, z):
                return "near"
            if self.queue:
                a = self.queue.pop(0)
            else:
                a = self.planner.act(lambda: self.map.traversable(x, z, relaxed), x, z, yaw, self.map.take_new_blocked())
                if a == "unreachable" and not relaxed:
                    relaxed = True
                    self.planner.set_goal(goal)
                    a = self.planner.act(lambda: self.map.traversable(x, z, True), x, z, yaw, self.map.take_new_blocked())
                if a in ("reached", "unreachable"):
                    return a
            obs = self._do(a, phase)
            if on_frame is not None and on_frame(obs):
                return "verified"
        return "unreachable"

    # ------------------------------------------------------------------ search
    def _accept(self, verdict, obs, rank: int) -> None:
        """Verified: go to the traversable cells near the matched pixels, face them, stop."""
        o = self.out
        pts = pixels_to_world(verdict.pixels, obs.depth, obs.c2w, self.agent.intrinsics) if verdict.pixels is not None \
            else np.zeros((0, 3))
        o.accepted_rank = rank
        if len(pts) == 0:
            o.outcome = "verified"
            return
        xz = pts[:, [0, 2]]
        centre = np.median(xz, axis=0)
        o.accepted_xz = [float(centre[0]), float(centre[1])]
        o.outcome = "verified"
        goal = self._goal_near(xz, float(self.cfg.stop_near_m), float(self.cfg.approach_max_m))
        if goal is not None:
            self.drive(goal, "approach")
        self._face(float(centre[0]), float(centre[1]), "face")

    def _scan(self, goal: GoalQuery, rank: int) -> bool:
        o = self.out
        x, z, _ = self.agent.pose()
        o.scan_points.append([float(x), float(z)])
        o.scanned.append(rank)
        first = str(self.cfg.scan_decision) == "first"
        best = None                                   # (verdict, obs) of the best-scoring passing frame
        for _ in range(int(self.cfg.scan_turns)):
            obs = self._do("turn_left", "scan")
            v = self.verifier.check(obs.rgb, obs.depth, goal)
            o.verify_calls += 1
            if v.accepted and (best is None or v.score > best[0].score):
                best = (v, obs)
                if first:
                    break
        if best is not None:
            self._accept(best[0], best[1], rank)
            return True
        o.rejected.append(rank)
        return False

    def _frontier(self, goal: GoalQuery) -> None:
        o = self.out
        blacklist = np.zeros(self.grid.shape, bool)
        every = int(self.cfg.frontier_verify_every)
        count = [0]
        state = {}

        def on_frame(obs):
            if self.verifier is None:
                return False
            count[0] += 1
            if count[0] % every:
                return False
            v = self.verifier.check(obs.rgb, obs.depth, goal)
            o.verify_calls += 1
            if v.accepted:
                state["v"], state["obs"] = v, obs
                return True
            return False

        while True:
            x, z, _ = self.agent.pose()
            trav = self.map.traversable(x, z)
            front = frontier_cells(self.map.explored, self.map.occupied) & trav & ~blacklist
            lab, n = ndimage.label(front, structure=np.ones((3, 3), bool))
            if n:
                sizes = np.bincount(lab.ravel(), minlength=n + 1)
                keep = sizes >= self.min_frontier_cells
                keep[0] = False
                front = keep[lab]
            src = np.zeros(self.grid.shape, bool)
            r, c = self.grid.to_cell(x, z)
            src[r, c] = True
            d = geodesic_distance(trav, src, self.grid.cell_m)
            if not (front & np.isfinite(d)).any():
                # no reachable frontier left: visit explored free cells far from where this subtask has been
                path = np.array([[x, z]] + [[e[1], e[2]] for e in o.log], float)
                front = self.map.explored & ~self.map.occupied & trav & ~blacklist & \
                    ~self._cells_near(path, float(self.cfg.revisit_m))
            cand = np.where(front, d, np.inf)
            cand = np.where(cand < float(self.cfg.frontier_reached_m), cand + 3.0, cand)
            i = int(np.argmin(cand))
            if not np.isfinite(cand.flat[i]):
                o.outcome = "no_frontier"
                return
            gr, gc = np.unravel_index(i, self.grid.shape)
            goal_cells = np.zeros(self.grid.shape, bool)
            goal_cells[gr, gc] = True
            gx, gz = self.grid.to_world(gr, gc)
            res = self.drive(goal_cells, "frontier",
                             near=lambda x, z: np.hypot(x - gx, z - gz) <= float(self.cfg.frontier_reached_m),
                             on_frame=on_frame)
            if res == "verified":
                self._accept(state["v"], state["obs"], 0)
                return
            rr = int(np.ceil(0.5 / self.grid.cell_m))
            blacklist[max(gr - rr, 0): gr + rr + 1, max(gc - rr, 0): gc + rr + 1] = True

    def run(self, goal: GoalQuery, candidates: np.ndarray, verify: bool) -> SubtaskOutcome:
        """One subtask: ``candidates`` [K, 3] world xyz in rank order (may be empty)."""
        self.out = o = SubtaskOutcome(candidates=[[float(v) for v in p] for p in np.asarray(candidates).reshape(-1, 3)])
        self.queue: list[str] = []
        self.stuck = StuckMonitor(self.cfg.planner, self.turn_deg)
        if verify and self.verifier is None:
            raise ValueError("verification requested without a verifier")
        try:
            for k, p in enumerate(np.asarray(candidates).reshape(-1, 3)[: int(self.cfg.top_k)]):
                rank = k + 1
                cx, cz = float(p[0]), float(p[2])
                g = self._goal_near(np.array([[cx, cz]]), float(self.cfg.approach_m), float(self.cfg.approach_max_m))
                if g is None:
                    o.unreachable.append(rank)
                    continue
                o.tried.append(rank)
                scan_m = float(self.cfg.scan_m)
                res = self.drive(g, f"candidate{rank}", near=(lambda x, z: np.hypot(x - cx, z - cz) <= scan_m) if verify else None)
                if res == "unreachable":
                    o.unreachable.append(rank)
                    continue
                if not verify:
                    self._face(cx, cz, "face")
                    o.accepted_rank, o.accepted_xz, o.outcome = rank, [cx, cz], "first_candidate"
                    return self._finish()
                if self._scan(goal, rank):
                    return self._finish()
            if verify:
                self._frontier(goal)
                if o.outcome == "verified":
                    return self._finish()
            # nothing accepted and nothing left: spend the rest of the budget turning in place? No:
            # the subtask ends here with a stop (fewer steps, the same failure).
            o.outcome = o.outcome or "no_candidates"
        except _Budget:
            o.outcome = "budget"
            return self._finish(stopped=False)
        return self._finish()

    def _finish(self, stopped: bool = True) -> SubtaskOutcome:
        """End the subtask: ``stopped`` = the agent issues STOP (logged as the action ``stop``; it costs no
        step); False = the step limit was spent without STOP (nothing logged: a forced end, not an action)."""
        self.out.stopped = bool(stopped)
        if stopped:
            x, z, yaw = self.agent.pose()
            self.out.log.append((self.out.steps, x, z, yaw, "stop", False, "stop"))
        return self.out
