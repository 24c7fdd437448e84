"""Memory-guided search for one subtask (LagMemo's navigation policy) and its frontier fallback.

For the method's candidates (top-k for the query, in rank order; world xyz and the memory's score):

1. goal cells = traversable cells within ``approach_m`` of the candidate (widened in 0.25 m steps up
   to ``approach_max_m`` when none is that close); drive there with the FMM planner until within
   ``scan_m`` of the candidate (or the goal cells are reached);
2. with verification, ``verify.rule=hypothesis`` (:class:`pipeline.nav.verify.ObjectVerifier`): the
   approach frames within ``verify.view_m`` that look at the candidate, then on arrival the frame facing
   it and ``verify.look_turns`` turns to each side, add their gated masks to one object hypothesis; when
   the candidate is not in view on arrival the agent first moves to a traversable cell within
   ``verify.reposition_m`` from which its own map has a clear line of sight to it. The hypothesis' fused,
   distractor-relative score plus ``memory_weight`` x the candidate's relative memory score must reach the
   modality's ``accept`` threshold. Accepted: walk to the traversable cells within ``stop_near_m`` of the
   object's back-projected points, face it, STOP. Rejected: the next candidate. When every candidate was
   visited without a pass, the best visited one is taken if it lies within ``floor_margin`` of the
   threshold (outcome ``best_visited``). With ``verify.budget_return`` the best object seen so far (a
   visited candidate, or an object seen during frontier search) is kept as a fallback: when the steps left
   only just cover the estimated walk back to it, the agent walks there and STOPs (outcome ``budget_best``);
   ``verify.rule=frame``: scan ``scan_turns`` x ``turn_deg`` in place and verify every scan frame by its
   best mask (``scan_decision=first`` takes the first passing frame, ``best`` the best of the scan; with
   ``verify.frame_gate`` the best of the masks within ``gate_m`` of the candidate, and the agent walks to
   that object; with ``verify.frame_return``, when every candidate was rejected, the one whose best gated
   mask scored highest is taken if that score lies within ``frame_floor_margin`` of the threshold, outcome
   ``best_visited``);
   without verification (``lagmemo_noverify``): after driving, face the candidate and stop;
3. no candidate left (or none given, the ``frontier`` method): frontier exploration on the online
   map, verifying every ``frontier_verify_every``-th frame (hypothesis rule: an object whose masks pass
   in at least ``verify.frontier_min_views`` frames), until one is accepted or the step limit
   (``max_steps``).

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
from pipeline.nav.verify import GoalQuery, Hypothesis, Verifier, pixels_to_world
from pipeline.world.explore import frontier_cells, geodesic_distance


class _Budget(Exception):
    """The subtask's step limit is spent."""


class _Return(Exception):
    """``verify.budget_return``: the steps left only just cover the walk back to the best object seen."""


@dataclass
class _Fallback:
    """The best-scoring object hypothesis seen so far in a subtask, and the way back to it."""

    score: float
    rank: int                           # candidate rank (0: found by frontier search)
    hyp: Hypothesis
    dist_m: np.ndarray                  # [Gz, Gx] geodesic metres to the cells within stop_near_m of its points


@dataclass
class SubtaskOutcome:
    steps: int = 0
    path_m: float = 0.0
    outcome: str = ""                   # verified | best_visited | budget_best | first_candidate | budget | no_frontier | no_candidates
    stopped: bool = False               # the agent issued STOP within the budget (False: the budget was spent)
    candidates: list = field(default_factory=list)       # [[x, y, z], ...] in rank order
    tried: list = field(default_factory=list)            # ranks driven to
    scanned: list = field(default_factory=list)          # ranks scanned
    rejected: list = field(default_factory=list)         # ranks scanned and rejected
    unreachable: list = field(default_factory=list)      # ranks with no reachable approach cell
    accepted_rank: int = -1             # rank of the accepted candidate (0 = during frontier search)
    accepted_xz: list = field(default_factory=list)      # matched object centre [x, z] (empty: none)
    scan_points: list = field(default_factory=list)      # [[x, z], ...] where scans were made
    visited: list = field(default_factory=list)          # hypothesis rule: [[rank, combined score (NaN: no view), views], ...]
    verify_calls: int = 0
    forgot_collisions: int = 0          # times the collision marks were dropped (map.forget_collisions)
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
        self.forward_m = float(getattr(agent, 'forward_m', 0.25))
        self.planner = FMMPlanner(self.grid, nav_cfg.planner, self.forward_m, self.turn_deg)
        self.fallback: _Fallback | None = None
        self.reach_m = float(agent.depth_range[1]) + 0.5
        self.min_frontier_cells = int(min_frontier_cells)
        self.step_ms: list[float] = []
        self.last_obs, self.n_frames = None, 0

    # ------------------------------------------------------------------ primitives
    def observe_and_map(self):
        obs = self.agent.observe()
        self.map.update(obs.depth, obs.c2w, self.reach_m)
        self.last_obs = obs
        self.n_frames += 1
        return obs

    def _do(self, action: str, phase: str):
        o = self.out
        if o.steps >= int(self.cfg.max_steps):
            raise _Budget()
        if self.fallback is not None:
            need = self._return_steps()
            if np.isfinite(need) and int(self.cfg.max_steps) - o.steps <= need:
                raise _Return()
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

    def _face(self, tx: float, tz: float, phase: str, on_frame=None) -> None:
        for _ in range(int(np.ceil(180.0 / self.turn_deg)) + 1):
            x, z, yaw = self.agent.pose()
            err = wrap_deg(yaw_towards(x, z, tx, tz) - yaw)
            if abs(err) <= float(self.cfg.planner.turn_tol_deg) or np.hypot(tx - x, tz - z) < 1e-6:
                return
            obs = self._do(turn_action(err), phase)
            if on_frame is not None:
                on_frame(obs)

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
        limit is spent. When the full base radius leaves no path, plans once more on the relaxed map;
        with ``map.forget_collisions``, when that leaves none either, once more without the collision marks."""
        self.planner.set_goal(goal)
        self.map.take_new_blocked()
        relaxed, forgot = False, False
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
                if a == "unreachable" and not forgot and self._forget_collisions():
                    forgot, relaxed = True, False
                    self.planner.set_goal(goal)
                    a = self.planner.act(lambda: self.map.traversable(x, z), x, z, yaw, self.map.take_new_blocked())
                if a in ("reached", "unreachable"):
                    return a
            obs = self._do(a, phase)
            if on_frame is not None and on_frame(obs):
                return "verified"
        return "unreachable"

    def _forget_collisions(self) -> bool:
        """``map.forget_collisions``: drop the collision marks (True when there were any; counted in
        ``forgot_collisions``)."""
        if not bool(self.cfg.map.forget_collisions) or not self.map.forget_collisions():
            return False
        self.out.forgot_collisions += 1
        return True

    # ------------------------------------------------------------------ search
    def _walk_to(self, xz: np.ndarray, rank: int, outcome: str) -> None:
        """Accepted: go to the traversable cells within ``stop_near_m`` of the object's ground points
        ``xz`` [P, 2] and face their median (STOP follows)."""
        o = self.out
        self.fallback = None                          # committed: nothing interrupts the walk to the stop
        centre = np.median(xz, axis=0)
        o.accepted_rank, o.accepted_xz, o.outcome = rank, [float(centre[0]), float(centre[1])], outcome
        goal = self._goal_near(xz, float(self.cfg.stop_near_m), float(self.cfg.approach_max_m))
        if goal is not None:
            self.drive(goal, "approach")
        self._face(float(centre[0]), float(centre[1]), "face")

    def _accept(self, verdict, obs, rank: int) -> None:
        """Frame rule, verified: walk to the matched pixels' points (stop in place when none has depth)."""
        pts = pixels_to_world(verdict.pixels, obs.depth, obs.c2w, self.agent.intrinsics) if verdict.pixels is not None \
            else np.zeros((0, 3))
        if len(pts) == 0:
            self.out.accepted_rank, self.out.outcome = rank, "verified"
            return
        self._walk_to(pts[:, [0, 2]], rank, "verified")

    def _scan(self, goal: GoalQuery, rank: int, xyz=None) -> bool:
        """Frame rule at candidate ``rank`` (world position ``xyz`` [3]): scan in place and accept the first
        (or best) passing frame; with ``verify.frame_gate`` only masks at the candidate count. A rejected
        gated scan leaves its best gated mask (score and points) in ``self.scan_best`` for ``frame_return``."""
        o, vc = self.out, self.cfg.verify
        x, z, _ = self.agent.pose()
        o.scan_points.append([float(x), float(z)])
        o.scanned.append(rank)
        first = str(self.cfg.scan_decision) == "first"
        gate = bool(vc.frame_gate) and xyz is not None and not (goal.modality == "image" and str(vc.image_mode) == "orb")
        best = None                                   # (verdict, obs, gated mask points) of the best passing frame
        seen = None                                   # gated: (score, points [P, 3]) of the best gated mask, passing or not
        for _ in range(int(self.cfg.scan_turns)):
            obs = self._do("turn_left", "scan")
            if gate:
                v, pts = self.verifier.check_gated(obs.rgb, obs.depth, obs.c2w, goal, xyz, rank)
                if len(pts) and (seen is None or v.score > seen[0]):
                    seen = (float(v.score), pts)
            else:
                v, pts = self.verifier.check(obs.rgb, obs.depth, goal, rank), None
            o.verify_calls += 1
            if v.accepted and (best is None or v.score > best[0].score):
                best = (v, obs, pts)
                if first:
                    break
        if best is not None:
            if gate:
                self._walk_to(best[2][:, [0, 2]], rank, "verified")
            else:
                self._accept(best[0], best[1], rank)
            return True
        o.rejected.append(rank)
        if seen is not None and (self.scan_best is None or seen[0] > self.scan_best[0]):
            self.scan_best = (seen[0], rank, seen[1])
        return False

    def _frontier(self, goal: GoalQuery) -> None:
        o = self.out
        blacklist = np.zeros(self.grid.shape, bool)
        every = int(self.cfg.frontier_verify_every)
        count = [0]
        state = {}

        hypothesis = self.verifier is not None and str(self.cfg.verify.rule) == "hypothesis"
        hook = self._frontier_hypothesis_hook(goal, state) if hypothesis else None

        def on_frame(obs):
            if self.verifier is None:
                return False
            count[0] += 1
            if count[0] % every:
                return False
            if hook is not None:
                return hook(obs)
            v = self.verifier.check(obs.rgb, obs.depth, goal)
            o.verify_calls += 1
            if v.accepted:
                state["v"], state["obs"] = v, obs
                return True
            return False

        forgot = False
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
                if not forgot and self._forget_collisions():
                    forgot = True
                    continue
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
                if hypothesis:
                    self._accept_hypothesis(state["hyp"], 0, "verified")
                else:
                    self._accept(state["v"], state["obs"], 0)
                return
            rr = int(np.ceil(0.5 / self.grid.cell_m))
            blacklist[max(gr - rr, 0): gr + rr + 1, max(gc - rr, 0): gc + rr + 1] = True

    # ------------------------------------------------------------------ hypothesis rule
    def _sees(self, cells_rc: np.ndarray, tx: float, tz: float) -> np.ndarray:
        """[C] bool: does the agent's own map give the cells ``cells_rc`` [C, 2] a clear line of sight to
        (tx, tz)? Occupied cells block it, except within ``verify.object_radius_m`` of the target (the object itself)."""
        g = self.grid
        if len(cells_rc) == 0:
            return np.zeros(0, bool)
        x0, z0 = g.to_world(cells_rc[:, 0], cells_rc[:, 1])                           # [C]
        dist = np.hypot(tx - x0, tz - z0)
        n = max(int(np.ceil(dist.max() / (0.5 * g.cell_m))), 1)
        t = np.linspace(0.0, 1.0, n + 1)[None, :]                                     # [1, S]
        px, pz = x0[:, None] + (tx - x0[:, None]) * t, z0[:, None] + (tz - z0[:, None]) * t   # [C, S]
        r, c = g.to_cell(px, pz)
        inside = g.inside(r, c)
        occ = np.zeros(px.shape, bool)
        occ[inside] = self.map.occupied[r[inside], c[inside]]
        occ &= np.hypot(px - tx, pz - tz) > float(self.cfg.verify.object_radius_m)
        return ~occ.any(axis=1)

    def _look(self, hyp: Hypothesis, goal: GoalQuery, obs, source: str) -> bool:
        """Score the latest frame ``obs`` for ``hyp`` when it looks at the candidate (once per frame);
        True when it does."""
        n = self.n_frames
        if n not in hyp.frames:
            hyp.frames[n] = self.verifier.visible(hyp.xyz, obs.depth, obs.c2w)
            if hyp.frames[n]:
                fm = self.verifier.frame_masks(obs.rgb, obs.depth, obs.c2w)
                self.out.verify_calls += 1
                self.verifier.observe(hyp, fm, goal, source)
        return hyp.frames[n]

    def _inspect(self, hyp: Hypothesis, goal: GoalQuery, rank: int) -> None:
        """On arrival: face the candidate (repositioning once when it is not in view), look to each side."""
        o, v = self.out, self.cfg.verify
        cx, cz = float(hyp.xyz[0]), float(hyp.xyz[2])
        x, z, _ = self.agent.pose()
        o.scan_points.append([float(x), float(z)])
        o.scanned.append(rank)
        self._face(cx, cz, "face", on_frame=lambda ob: self._look(hyp, goal, ob, "face"))
        if not self._look(hyp, goal, self.last_obs, "face"):
            x, z, _ = self.agent.pose()
            trav = self.map.traversable(x, z)
            ring = self._cells_near(np.array([[cx, cz]]), float(v.reposition_m)) & trav
            ring &= ~self._cells_near(np.array([[cx, cz]]), float(v.object_radius_m))
            cells = np.argwhere(ring)
            ok = self._sees(cells, cx, cz)
            if ok.any():
                goal_cells = np.zeros(self.grid.shape, bool)
                goal_cells[cells[ok, 0], cells[ok, 1]] = True
                self.drive(goal_cells, "reposition")
                self._face(cx, cz, "face")
                self._look(hyp, goal, self.last_obs, "face")
        n = int(v.look_turns)                 # left n (looking), right 2n (looking past the centre)
        for _ in range(n):
            self._look(hyp, goal, self._do("turn_left", "look"), "look")
        for i in range(2 * n):
            obs = self._do("turn_right", "look")
            if i >= n:
                self._look(hyp, goal, obs, "look")

    def _accept_hypothesis(self, hyp: Hypothesis, rank: int, outcome: str) -> None:
        """Hypothesis rule, accepted: walk to the object's back-projected points (its position if none)."""
        xz = hyp.footprint_xz()
        self._walk_to(xz if len(xz) else hyp.xyz[[0, 2]][None], rank, outcome)

    def _offer(self, hyp: Hypothesis, rank: int, score: float) -> None:
        """``verify.budget_return``: keep ``hyp`` as the fallback when it has a view and beats the current
        one (with the geodesic distance field to its stop cells, computed once on today's map)."""
        if not bool(self.cfg.verify.budget_return) or not hyp.n_views or not np.isfinite(score):
            return
        if self.fallback is not None and score <= self.fallback.score:
            return
        xz = hyp.footprint_xz()
        goal = self._goal_near(xz if len(xz) else hyp.xyz[[0, 2]][None], float(self.cfg.stop_near_m),
                               float(self.cfg.approach_max_m))
        if goal is None:
            return
        x, z, _ = self.agent.pose()
        dist = geodesic_distance(self.map.traversable(x, z), goal, self.grid.cell_m)        # [Gz, Gx]
        self.fallback = _Fallback(float(score), int(rank), hyp, dist)

    def _return_steps(self) -> float:
        """Estimated steps from here to the fallback's stop (inf when the way back is unknown)."""
        x, z, _ = self.agent.pose()
        r, c = self.grid.to_cell(x, z)
        if not self.grid.inside(r, c):
            return float("inf")
        d = float(self.fallback.dist_m[r, c])
        v = self.cfg.verify
        return d / self.forward_m * float(v.return_path_factor) + int(v.return_margin_steps)

    def visit(self, goal: GoalQuery, rank: int, xyz, memory_score: float = 0.0) -> Hypothesis | None:
        """Drive to one candidate (approach frames within ``verify.view_m`` join its hypothesis) and
        inspect it on arrival; None when no approach cell is reachable (``unreachable`` records the rank)."""
        o = self.out
        hyp = Hypothesis(xyz, memory_score)
        cx, cz = float(hyp.xyz[0]), float(hyp.xyz[2])
        g = self._goal_near(np.array([[cx, cz]]), float(self.cfg.approach_m), float(self.cfg.approach_max_m))
        if g is None:
            o.unreachable.append(rank)
            return None
        o.tried.append(rank)
        view_m, scan_m = float(self.cfg.verify.view_m), float(self.cfg.scan_m)

        def on_frame(obs):
            x, z, _ = self.agent.pose()
            if np.hypot(x - cx, z - cz) <= view_m:
                self._look(hyp, goal, obs, "approach")
            return False

        res = self.drive(g, f"candidate{rank}", near=lambda x, z: np.hypot(x - cx, z - cz) <= scan_m, on_frame=on_frame)
        if res == "unreachable":
            o.unreachable.append(rank)
            return None
        self._inspect(hyp, goal, rank)
        return hyp

    def _candidates_hypothesis(self, goal: GoalQuery, cands: np.ndarray, scores: np.ndarray) -> bool:
        """Visit the candidates in memory order (module doc, step 2); True when one was accepted."""
        o, v = self.out, self.verifier
        thr = v.threshold(goal)
        best_score = float(np.max(scores)) if len(scores) else 0.0
        visited: list[tuple[float, int, Hypothesis]] = []
        for k, p in enumerate(cands):
            rank = k + 1
            hyp = self.visit(goal, rank, p, float(scores[k]) - best_score)
            if hyp is None:
                continue
            score = v.combined_score(hyp, goal)
            o.visited.append([float(rank), float(score) if np.isfinite(score) else float("nan"), float(hyp.n_views)])
            if hyp.n_views and score >= thr:
                self._accept_hypothesis(hyp, rank, "verified")
                return True
            o.rejected.append(rank)
            if hyp.n_views:
                visited.append((score, rank, hyp))
                self._offer(hyp, rank, score)
        if visited:
            score, rank, hyp = max(visited, key=lambda t: (t[0], -t[1]))
            if score >= thr - float(self.cfg.verify.floor_margin):
                self._accept_hypothesis(hyp, rank, "best_visited")
                return True
        return False

    def _frontier_hypothesis_hook(self, goal: GoalQuery, state: dict):
        """``on_frame`` of the frontier search, hypothesis rule: masks passing the threshold gather into
        hypotheses (one per ``gate_m`` neighbourhood); True once one has ``frontier_min_views`` views and
        passes fused."""
        v, vc = self.verifier, self.cfg.verify
        thr = v.threshold(goal)
        hyps: list[Hypothesis] = []

        def on_frame(obs) -> bool:
            fm = v.frame_masks(obs.rgb, obs.depth, obs.c2w)
            self.out.verify_calls += 1
            if len(fm.ok) == 0 or not fm.ok.any():
                return False
            s = v.score_feature(fm.features, v.goal_vectors(goal))                     # [M]
            added: set[int] = set()
            for m in np.argsort(-s, kind="stable"):
                if not fm.ok[m] or s[m] < thr:
                    continue
                c = fm.centres[m]
                near = [i for i, h in enumerate(hyps)
                        if np.hypot(h.xyz[0] - c[0], h.xyz[2] - c[2]) <= float(vc.gate_m)]
                if near:
                    i = near[0]
                    if i in added:
                        continue
                else:
                    hyps.append(Hypothesis(c))
                    i = len(hyps) - 1
                hyps[i].add(fm.features[m], fm.points[m], float(s[m]), "frontier")
                added.add(i)
            for i in sorted(added):
                h = hyps[i]
                score = v.onsite_score(h, goal)
                if h.n_views >= int(vc.frontier_min_views) and score >= thr:
                    state["hyp"] = h
                    return True
                self._offer(h, 0, score)                # no memory term off the candidate list
            return False

        return on_frame

    def run(self, goal: GoalQuery, candidates: np.ndarray, verify: bool,
            scores: np.ndarray | None = None) -> SubtaskOutcome:
        """One subtask: ``candidates`` [K, 3] world xyz in rank order (may be empty), ``scores`` [K] the
        memory's retrieval scores (None: all equal)."""
        cands = np.asarray(candidates, np.float64).reshape(-1, 3)[: int(self.cfg.top_k)]         # [K, 3]
        scores = np.zeros(len(cands)) if scores is None else np.asarray(scores, np.float64).reshape(-1)[: len(cands)]
        self.out = o = SubtaskOutcome(candidates=[[float(v) for v in p] for p in cands])
        self.queue: list[str] = []
        self.stuck = StuckMonitor(self.cfg.planner, self.turn_deg)
        self.fallback = None
        self.scan_best: tuple | None = None           # frame rule: (score, rank, points [P, 3]) of the best rejected gated scan
        if verify and self.verifier is None:
            raise ValueError("verification requested without a verifier")
        try:
            if verify and str(self.cfg.verify.rule) == "hypothesis":
                if self._candidates_hypothesis(goal, cands, scores):
                    return self._finish()
                cands = cands[:0]
            for k, p in enumerate(cands):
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
                if self._scan(goal, rank, p):
                    return self._finish()
            if verify and bool(self.cfg.verify.frame_return) and self.scan_best is not None:
                score, rank, pts = self.scan_best
                if score >= self.verifier.frame_threshold(goal, rank) - float(self.cfg.verify.frame_floor_margin):
                    self._walk_to(pts[:, [0, 2]], rank, "best_visited")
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
        except _Return:
            fb = self.fallback
            try:
                self._accept_hypothesis(fb.hyp, fb.rank, "budget_best")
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
