"""Episodes: the goal set's episodes, subtasks in order; one agent and one map per episode.

Every episode starts where the exploration ended (its last recorded pose; LagMemo's subtask 0 is
the exploration) with the map the exploration built from its depth
(:func:`pipeline.nav.maps.map_from_exploration`, a fresh copy per episode); each subtask starts
where the previous one stopped and keeps the map. The inputs are what a user would give: the
queries (modality, text, goal picture), the query embeddings and the method's candidates.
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

SUBTASK_COLUMNS = ("method", "goal_id", "episode", "subtask", "modality", "steps", "path_m", "start_x", "start_z",
                   "start_yaw", "stop_x", "stop_z", "stop_yaw", "outcome", "n_candidates", "candidates", "tried",
                   "scanned", "rejected", "unreachable", "accepted_rank", "accepted_xz", "scan_points", "visited",
                   "verify_calls", "collisions", "recoveries", "seconds")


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


def run_method(method: str, verify: bool, queries: pd.DataFrame, candidates: dict, embeddings: dict,
               goal_images, sim, base_map: NavMap, start_pose: tuple[float, float, float], nav_cfg,
               verifier: Verifier | None, turn_deg: float, min_frontier_cells: int,
               progress: bool = False) -> MethodRun:
    """Navigate every subtask of ``queries`` (from :func:`query_view`) with one method.

    ``candidates[goal_id]`` [K, 3] world xyz in rank order; ``embeddings[goal_id]`` [D];
    ``goal_images`` indexable [N, h, w, 3] uint8 (image goals); ``sim`` a
    :class:`~pipeline.nav.sim.NavSimulator` (the agent gets an :class:`AgentView` of it only).
    """
    import time

    agent = AgentView(sim)
    rows, steps, plan_ms, fmm_ms = [], [], [], []
    bar = tqdm(total=len(queries), desc=f"navigate: {method}", disable=not progress, leave=False)
    for ep, sub in queries.groupby("episode", sort=False):
        agent.reset(*start_pose)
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
            cand = np.asarray(candidates.get(g["goal_id"], np.zeros((0, 3))), np.float64)   # [K, 3] or [K, 4] (+ score)
            cand = cand.reshape(len(cand), -1) if cand.size else np.zeros((0, 3))
            out = nav.run(gq, cand[:, :3], verify, scores=cand[:, 3] if cand.shape[1] > 3 else None)
            x, z, yaw = agent.pose()
            rows.append({
                "method": method, "goal_id": str(g["goal_id"]), "episode": int(ep), "subtask": int(g["subtask"]),
                "modality": str(g["modality"]), "steps": out.steps, "path_m": out.path_m,
                "start_x": sx, "start_z": sz, "start_yaw": syaw, "stop_x": x, "stop_z": z, "stop_yaw": yaw,
                "outcome": out.outcome, "n_candidates": len(out.candidates), "candidates": out.candidates,
                "tried": out.tried, "scanned": out.scanned, "rejected": out.rejected, "unreachable": out.unreachable,
                "accepted_rank": out.accepted_rank, "accepted_xz": out.accepted_xz, "scan_points": out.scan_points,
                "visited": out.visited,
                "verify_calls": out.verify_calls, "collisions": out.collisions, "recoveries": out.recoveries,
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
