"""Navigation playback for the viewer: reads the ``navigate`` (and, if present, ``score_nav``) artifact.

Navigation is optional: when the scene's ``navigate`` artifact is not in the store at the current
config's key (resolved as ``python -m pipeline status`` does, on the ``score_nav`` target) the
viewer's panel names the command that makes it. Nothing is computed here: the agent's poses are the
``steps.parquet`` log, candidates / scan points / stop pose are ``subtasks.parquet`` columns, the
target instances are the goals table's positions and the success line is ``score_nav``'s verdict.
World frame: Habitat's (y up, metres); the agent moves on the ground plane (x, z).
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass

import numpy as np
import pandas as pd


def nav_command(cfg, overrides: list[str] | None = None) -> str:
    """The command that builds the navigation artifacts for this config (``make navigate SCENE=...``)."""
    extra = [o for o in (overrides or []) if not o.startswith(("scene=", "view.", "command=", "stage="))]
    args = f" ARGS={shlex.quote(' '.join(extra))}" if extra else ""
    return f"make navigate SCENE={cfg.scene.name}{args}"


@dataclass
class NavData:
    """The navigate artifact's tables (one scene, one config)."""

    subtasks: pd.DataFrame         # navigate subtasks.parquet (one row per method and subtask)
    steps: pd.DataFrame            # navigate steps.parquet: method, goal_id, step, x, z, yaw, action, collided, phase
    per_subtask: pd.DataFrame | None   # score_nav per_subtask.parquet (success, d_stop, spl, failure) or None
    methods: list                  # navigate's method names, in its order
    success_m: float               # nav.success_m (score_nav's success radius, geodesic metres)

    def episodes(self, method: str) -> list[int]:
        s = self.subtasks[self.subtasks["method"] == method]
        return [int(e) for e in dict.fromkeys(s["episode"])]

    def subtask_ids(self, method: str, episode: int) -> list[int]:
        s = self.subtasks[(self.subtasks["method"] == method) & (self.subtasks["episode"] == int(episode))]
        return [int(t) for t in s.sort_values("subtask", kind="stable")["subtask"]]

    def row(self, method: str, episode: int, subtask: int) -> pd.Series:
        s = self.subtasks
        r = s[(s["method"] == method) & (s["episode"] == int(episode)) & (s["subtask"] == int(subtask))]
        if r.empty:
            from pipeline.errors import UserError

            raise UserError(f"navigation has no subtask {subtask} of episode {episode} for method {method}")
        return r.iloc[0]

    def score_row(self, method: str, goal_id: str) -> pd.Series | None:
        p = self.per_subtask
        if p is None:
            return None
        r = p[(p["method"] == method) & (p["goal_id"] == goal_id)]
        return None if r.empty else r.iloc[0]


def resolve_navigation(cfg) -> tuple[dict | None, str]:
    """({"navigate": Artifact, "score_nav": Artifact or None} or None, why) at the current config's keys."""
    from pipeline.runner import compute_keys, load_registry, store_for

    scene = str(cfg.scene.name)
    from pipeline.errors import UserError

    try:
        keys = compute_keys(load_registry(), cfg, "score_nav")
    except UserError as e:          # navigation is optional: a config it cannot key is a line, not an error
        return None, f"navigation unavailable ({e})"
    store = store_for(cfg)
    nav = store.get(scene, "navigate", keys["navigate"])
    if nav is None:
        return None, f"no navigate artifact {keys['navigate']} for scene {scene}"
    return {"navigate": nav, "score_nav": store.get(scene, "score_nav", keys["score_nav"])}, ""


def load_navigation(cfg, arts: dict) -> NavData:
    nav = arts["navigate"]
    sub = nav.table("subtasks")
    per = arts["score_nav"].table("per_subtask") if arts.get("score_nav") is not None else None
    return NavData(sub, nav.table("steps"), per, list(nav.attrs.get("methods", list(dict.fromkeys(sub["method"])))),
                   float(cfg.nav.success_m))


def _points(value, width: int) -> np.ndarray:
    """A list cell (candidates [[x, y, z]], scan points [[x, z]], accepted [x, z]) -> [K, width] float64."""
    if value is None:
        return np.zeros((0, width))
    flat = [float(c) for p in value for c in (np.ravel(p) if np.ndim(p) else [p])]   # nested or flat ([x, z])
    return np.asarray(flat, np.float64).reshape(-1, width)


@dataclass
class Playback:
    """One subtask's trajectory: pose 0 is the start, pose k the pose after the k-th logged action."""

    method: str
    goal_id: str
    episode: int
    subtask: int
    modality: str
    xz: np.ndarray             # [S + 1, 2] agent ground position per pose, metres
    yaw: np.ndarray            # [S + 1] heading, degrees (0 = facing -z, Habitat's convention)
    actions: list              # [S] action after which pose k (k >= 1) holds
    phases: list               # [S] phase of each action (approach, scan, frontier, stop, ...)
    candidates: np.ndarray     # [K, 3] the method's candidates, rank order (rank = index + 1)
    scan_points: np.ndarray    # [P, 2] ground (x, z) where the agent scanned
    stop: tuple                # (x, z, yaw_deg) where it stopped
    accepted_xz: np.ndarray    # [0 or 1, 2] the matched object's ground centre (verified / first candidate)
    outcome: str               # navigate's outcome: verified | first_candidate | budget | no_frontier | ...
    steps: int
    path_m: float

    @property
    def n_poses(self) -> int:
        return int(len(self.xz))

    def pose(self, k: int) -> tuple[float, float, float]:
        """(x, z, yaw_deg) after step ``k`` (clamped to 0 .. n_poses - 1)."""
        k = int(np.clip(k, 0, self.n_poses - 1))
        return float(self.xz[k, 0]), float(self.xz[k, 1]), float(self.yaw[k])

    def trail(self, k: int) -> np.ndarray:
        """[k + 1, 2] the path walked up to step ``k``."""
        return self.xz[:int(np.clip(k, 0, self.n_poses - 1)) + 1]

    def scans_done(self, k: int) -> np.ndarray:
        """[P', 2] scan points the agent has reached by step ``k`` (within half a cell of its trail)."""
        if not len(self.scan_points):
            return self.scan_points
        d = np.linalg.norm(self.scan_points[:, None, :] - self.trail(k)[None], axis=2).min(axis=1)   # [P]
        return self.scan_points[d < 1e-3]


def playback(data: NavData, method: str, episode: int, subtask: int) -> Playback:
    """The :class:`Playback` of one subtask, from the navigate tables (no recomputation)."""
    r = data.row(method, episode, subtask)
    s = data.steps[(data.steps["method"] == method) & (data.steps["goal_id"] == r["goal_id"])].sort_values("step", kind="stable")
    xz = np.concatenate([[[float(r["start_x"]), float(r["start_z"])]], s[["x", "z"]].to_numpy(np.float64)])
    yaw = np.concatenate([[float(r["start_yaw"])], s["yaw"].to_numpy(np.float64)])
    return Playback(method, str(r["goal_id"]), int(r["episode"]), int(r["subtask"]), str(r["modality"]), xz, yaw,
                    [str(a) for a in s["action"]], [str(p) for p in s["phase"]], _points(r["candidates"], 3),
                    _points(r["scan_points"], 2), (float(r["stop_x"]), float(r["stop_z"]), float(r["stop_yaw"])),
                    _points(r["accepted_xz"], 2), str(r["outcome"]), int(r["steps"]), float(r["path_m"]))


def outcome_line(data: NavData, pb: Playback) -> str:
    """navigate's outcome and, when ``score_nav`` ran, its SUCCESS / MISS verdict (ground truth, scoring only)."""
    acc = ""
    if pb.outcome in ("verified", "first_candidate"):
        r = data.row(pb.method, pb.episode, pb.subtask)
        rank = r["accepted_rank"]
        acc = f" (candidate {int(rank)})" if rank is not None and np.isfinite(float(rank)) and int(rank) > 0 else ""
    head = f"{pb.method} {pb.goal_id} ({pb.modality}): {pb.outcome}{acc}, {pb.steps} steps, {pb.path_m:.2f} m"
    sr = data.score_row(pb.method, pb.goal_id)
    if sr is None:
        return head + "; not scored (score_nav missing)"
    if "d_stop_footprint" in sr:             # the primary rule: STOP within success_m of the target's footprint
        dist, what = float(sr["d_stop_footprint"]), "the target's footprint"
    else:                                    # a score_nav table without it: the distance to a view point
        dist, what = float(sr["d_stop"]), "a view point"
    if bool(sr["success"]):
        return head + f"; SUCCESS (STOP {dist:.2f} m from {what} <= {data.success_m:g} m, SPL {float(sr['spl']):.2f})"
    if not np.isfinite(dist):
        return head + f"; MISS ({what} not reachable)"
    forced = ", no STOP: step limit" if "stopped" in sr and not bool(sr["stopped"]) else ""
    return head + f"; MISS ({dist:.2f} m from {what}{forced}" + (f", {sr['failure']})" if sr.get("failure") else ")")
