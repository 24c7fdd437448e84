"""Episodes: the goal set's episodes, subtasks in order; one agent and one map per episode.

Every episode starts at its own start pose (:func:`start_poses`: a seeded random navigable pose
from which the explored map is reachable, the same for every method) with the map the exploration
built from its depth (:func:`pipeline.nav.maps.map_from_exploration`, a fresh copy per episode);
each subtask starts where the previous one ended and keeps the map. The inputs are what a user
would give: the queries (modality, text, goal picture), the query embeddings and the method's
candidates.

Start poses are experiment setup, like Habitat's navmesh sampling: :func:`start_poses` reads the
simulator's true navigable grid (in the stage glue), the agent only the pose it is put at.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from tqdm import tqdm

from pipeline.nav.maps import NavMap
from pipeline.nav.policy import Navigator
from pipeline.nav.sim import AgentView
from pipeline.nav.verify import GoalQuery, Verifier

#: the goals columns the agent may read (no positions, instance ids or categories)
QUERY_COLUMNS = ("goal_id", "episode", "subtask", "modality", "query", "image_index", "scorable")

SUBTASK_COLUMNS = ("method", "goal_id", "episode", "subtask", "modality", "episode_start_x", "episode_start_z",
                   "episode_start_yaw", "steps", "path_m", "start_x", "start_z",
                   "start_yaw", "stop_x", "stop_z", "stop_yaw", "outcome", "stopped", "n_candidates", "candidates", "tried",
                   "scanned", "rejected", "unreachable", "accepted_rank", "accepted_xz", "scan_points", "visited",
                   "verify_calls", "forgot_collisions", "collisions", "recoveries", "seconds")


@dataclass
class MethodRun:
    subtasks: pd.DataFrame        # one row per subtask (SUBTASK_COLUMNS)
    steps: pd.DataFrame           # one row per step: method, goal_id, step, x, z, yaw, action, collided, phase
    plan_ms: np.ndarray           # [S] planner time per call
    fmm_ms: np.ndarray            # [R] time per field recomputation


def query_view(goals: pd.DataFrame) -> pd.DataFrame:
    """The goals table reduced to what the agent may read, scorable goals only, in episode order."""
    q = goals[[c for c in QUERY_COLUMNS if c in goals.columns]].copy()
    if "scorable" in q:
        q = q[q["scorable"].astype(bool)]
    return q.sort_values(["episode", "subtask"], kind="stable").reset_index(drop=True)


def select_subtasks(q: pd.DataFrame, max_episodes: int, max_subtasks: int) -> pd.DataFrame:
    eps = list(dict.fromkeys(q["episode"]))
    if max_episodes > 0:
        eps = eps[:max_episodes]
    q = q[q["episode"].isin(eps)]
    if max_subtasks > 0:
        q = q.groupby("episode", sort=False).head(max_subtasks)
    return q.reset_index(drop=True)


def start_poses(navigable: np.ndarray, explored: np.ndarray, grid, episodes, seed: int,
                scene_seed: int) -> dict[int, tuple[float, float, float]]:
    """Episode -> start pose (x, z, yaw_deg): a cell centre drawn uniformly from the navigable cells of
    the 4-connected component of ``navigable`` [Gz, Gx] (true navigability for the base radius) that
    holds the most ``explored`` [Gz, Gx] cells (the exploration's map: reachable from every start), and
    a heading uniform in [0, 360). Each episode's draw uses ``np.random.default_rng([seed, scene_seed,
    episode])`` only, so a pose depends on neither the method nor the other episodes."""
    from scipy import ndimage

    from pipeline.errors import UserError

    nav = np.asarray(navigable, bool)
    lab, n = ndimage.label(nav)                            # 4-connected: every step between cells is free
    counts = np.bincount(lab[nav & np.asarray(explored, bool)], minlength=n + 1)
    counts[0] = 0
    if n == 0 or counts.max() == 0:
        raise UserError("no navigable cell of the house lies in the explored map; rerun explore (its map is empty)")
    cells = np.argwhere(lab == int(np.argmax(counts)))     # [C, 2] (row, col), row-major: deterministic
    out = {}
    for ep in episodes:
        rng = np.random.default_rng([int(seed), int(scene_seed), int(ep)])
        r, c = cells[int(rng.integers(len(cells)))]
        x, z = grid.to_world(r, c)
        out[int(ep)] = (float(x), float(z), round(float(rng.uniform(0.0, 360.0)), 6))
    return out


def order_candidates(cand: np.ndarray, x: float, z: float, order: str, keep: int) -> np.ndarray:
    """[K', C] candidates ``cand`` [K, C] (C = 3: world xyz, or 4: xyz and the retrieval score) in
    ``order``: ``rank`` (as given) or ``nearest`` (ground-plane distance from (x, z), stable), then the
    first ``keep`` (0 = all)."""
    cand = np.asarray(cand, np.float64)
    cand = cand.reshape(len(cand), -1) if cand.size else np.zeros((0, 3))
    if order == "nearest" and len(cand):
        cand = cand[np.argsort(np.hypot(cand[:, 0] - x, cand[:, 2] - z), kind="stable")]
    return cand[:keep] if keep > 0 else cand


def run_method(method: str, verify: bool, queries: pd.DataFrame, candidates: dict, embeddings: dict,
               goal_images, sim, base_map: NavMap, starts: dict, nav_cfg,
               verifier: Verifier | None, turn_deg: float, min_frontier_cells: int,
               progress: bool = False, order: str = "rank", keep: int = 0) -> MethodRun:
    """Navigate every subtask of ``queries`` (from :func:`query_view`) with one method.

    ``candidates[goal_id]`` [K, 3] world xyz in rank order (re-ordered per subtask by ``order`` /
    ``keep``, :func:`order_candidates`, from the subtask's start position); ``embeddings[goal_id]``
    [D]; ``goal_images`` indexable [N, h, w, 3] uint8 (image goals); ``starts[episode]`` the
    episode's start pose (x, z, yaw_deg) (:func:`start_poses`); ``sim`` a
    :class:`~pipeline.nav.sim.NavSimulator` (the agent gets an :class:`AgentView` of it only).
    """
    import time

    agent = AgentView(sim)
    rows, steps, plan_ms, fmm_ms = [], [], [], []
    bar = tqdm(total=len(queries), desc=f"navigate: {method}", disable=not progress, leave=False)
    for ep, sub in queries.groupby("episode", sort=False):
        ex, ez, eyaw = starts[int(ep)]
        agent.reset(ex, ez, eyaw)
        nav = Navigator(agent, base_map.copy(), nav_cfg, verifier, turn_deg, min_frontier_cells)
        nav.observe_and_map()
        for _, g in sub.iterrows():
            t0 = time.perf_counter()
            img = None
            if g["modality"] == "image" and goal_images is not None and int(g["image_index"]) >= 0:
                img = np.asarray(goal_images[int(g["image_index"])])
            gq = GoalQuery(str(g["goal_id"]), str(g["modality"]), np.asarray(embeddings.get(g["goal_id"]), np.float32)
                           if g["goal_id"] in embeddings else np.zeros(1, np.float32), img)
            sx, sz, syaw = agent.pose()
            cand = order_candidates(candidates.get(g["goal_id"], np.zeros((0, 3))), sx, sz, order, int(keep))
            out = nav.run(gq, cand[:, :3], verify, scores=cand[:, 3] if cand.shape[1] > 3 else None)
            x, z, yaw = agent.pose()
            rows.append({
                "method": method, "goal_id": str(g["goal_id"]), "episode": int(ep), "subtask": int(g["subtask"]),
                "modality": str(g["modality"]), "episode_start_x": float(ex), "episode_start_z": float(ez),
                "episode_start_yaw": float(eyaw), "steps": out.steps, "path_m": out.path_m,
                "start_x": sx, "start_z": sz, "start_yaw": syaw, "stop_x": x, "stop_z": z, "stop_yaw": yaw,
                "outcome": out.outcome, "stopped": bool(out.stopped), "n_candidates": len(out.candidates), "candidates": out.candidates,
                "tried": out.tried, "scanned": out.scanned, "rejected": out.rejected, "unreachable": out.unreachable,
                "accepted_rank": out.accepted_rank, "accepted_xz": out.accepted_xz, "scan_points": out.scan_points,
                "visited": out.visited,
                "verify_calls": out.verify_calls, "forgot_collisions": out.forgot_collisions, "collisions": out.collisions, "recoveries": out.recoveries,
                "seconds": time.perf_counter() - t0,
            })
            for (k, sx_, sz_, syaw_, a, col, ph) in out.log:
                steps.append((method, str(g["goal_id"]), k, sx_, sz_, syaw_, a, col, ph))
            bar.update(1)
        plan_ms += nav.planner.plan_ms
        fmm_ms += nav.planner.fmm_ms
    bar.close()
    sub_df = pd.DataFrame(rows, columns=list(SUBTASK_COLUMNS))
    step_df = pd.DataFrame(steps, columns=["method", "goal_id", "step", "x", "z", "yaw", "action", "collided", "phase"])
    return MethodRun(sub_df, step_df, np.asarray(plan_ms), np.asarray(fmm_ms))
