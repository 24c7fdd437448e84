"""Goal-localisation metrics (GOAT-Core reference rule).

A prediction's distance to a goal is the Euclidean distance on the ground
plane (world x, z; height y ignored) to the *nearest* ground-truth instance.
A goal succeeds when any of its top-k predictions is within
``success_radius_m`` (1.5 m). Units: metres, world frame (Habitat, y up).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline.errors import UserError

MODALITIES = ("object", "text", "image")


def ground_plane_distance(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Distance of each prediction [K, 3] to its nearest ground-truth position [M, 3] on (x, z): [K] metres."""
    pred = np.asarray(pred, dtype=np.float64).reshape(-1, 3)
    gt = np.asarray(gt, dtype=np.float64).reshape(-1, 3)
    if len(gt) == 0:
        raise UserError("scoring: a goal has no ground-truth positions; mark it scorable=false in goals.parquet")
    if len(pred) == 0:
        return np.zeros(0)
    d = pred[:, None, [0, 2]] - gt[None, :, [0, 2]]                   # [K, M, 2]
    return np.sqrt((d ** 2).sum(-1)).min(axis=1)


def score_goal(pred: np.ndarray, gt: np.ndarray, radius_m: float, top_k: int = 5) -> tuple[bool, float, int]:
    """(success, best distance of the top-k in metres (inf if no prediction), 1-based rank of the best (0 if none)).

    ``pred`` [K, 3] is in rank order; only the first ``top_k`` count.
    """
    d = ground_plane_distance(np.asarray(pred).reshape(-1, 3)[:top_k], gt)
    if len(d) == 0:
        return False, float("inf"), 0
    i = int(np.argmin(d))
    return bool(d[i] <= radius_m), float(d[i]), i + 1


def per_goal_scores(predictions: pd.DataFrame, goals: pd.DataFrame, radius_m: float, top_k: int = 5,
                    methods: list[str] | None = None) -> pd.DataFrame:
    """One row per (method, scorable goal): success, best_distance_m, best_rank, n_predictions.

    ``predictions``: {method, goal_id, rank, x, y, z, score}; ``goals``: {goal_id, modality, positions, scorable}.
    A scorable goal a method returned nothing for counts as a failure (best_distance_m = inf).
    """
    g = goals[goals["scorable"].astype(bool)] if "scorable" in goals else goals
    methods = list(methods) if methods is not None else list(dict.fromkeys(predictions["method"]))
    by_key = {k: v.sort_values("rank") for k, v in predictions.groupby(["method", "goal_id"], sort=False)}
    rows = []
    for _, goal in g.iterrows():
        gt = np.asarray([np.asarray(p, dtype=np.float64) for p in goal["positions"]]).reshape(-1, 3)
        for m in methods:
            p = by_key.get((m, goal["goal_id"]))
            xyz = p[["x", "y", "z"]].to_numpy() if p is not None else np.zeros((0, 3))
            ok, best, rank = score_goal(xyz, gt, radius_m, top_k)
            rows.append({"method": m, "goal_id": goal["goal_id"], "modality": goal["modality"], "success": ok,
                         "best_distance_m": best, "best_rank": rank, "n_predictions": min(len(xyz), top_k)})
    return pd.DataFrame(rows, columns=["method", "goal_id", "modality", "success", "best_distance_m", "best_rank",
                                       "n_predictions"])


def aggregate_scores(per_goal: pd.DataFrame, methods: list[str] | None = None, top_k: int = 5) -> pd.DataFrame:
    """scores table: {method, modality (object/text/image/average), n, success (0-1), mean_best_distance_m,
    mean_predictions, share_fewer}.

    ``average`` is over all scored goals of the method (not the mean of the three modality rates).
    ``mean_best_distance_m`` averages over goals with at least one prediction (NaN if none).
    ``mean_predictions``: predictions the method returned per goal (at most ``top_k``); ``share_fewer``: the
    share of goals with fewer than ``top_k`` (VLMaps' labels mode returns only the regions labelled as the goal).
    """
    methods = list(methods) if methods is not None else list(dict.fromkeys(per_goal["method"]))
    rows = []
    for m in methods:
        pm = per_goal[per_goal["method"] == m]
        for mod in (*MODALITIES, "average"):
            sub = pm if mod == "average" else pm[pm["modality"] == mod]
            d = sub["best_distance_m"].to_numpy(dtype=np.float64)
            d = d[np.isfinite(d)]
            npred = sub["n_predictions"].to_numpy(dtype=np.float64) if "n_predictions" in sub else np.zeros(0)
            rows.append({"method": m, "modality": mod, "n": int(len(sub)),
                         "success": float(sub["success"].mean()) if len(sub) else float("nan"),
                         "mean_best_distance_m": float(d.mean()) if len(d) else float("nan"),
                         "mean_predictions": float(npred.mean()) if len(npred) else float("nan"),
                         "share_fewer": float((npred < top_k).mean()) if len(npred) else float("nan")})
    return pd.DataFrame(rows, columns=["method", "modality", "n", "success", "mean_best_distance_m",
                                       "mean_predictions", "share_fewer"])
