"""Failure breakdown of LagMemo misses (as in the paper's analysis, with a stricter "in memory").

An entry **holds** a goal's target when at least ``hold_share`` (0.5) of its Gaussians (and at least
``min_gaussians``) have their means inside a ground-truth instance box grown by ``box_margin_m``
(without boxes, e.g. GOAT-Core, a cube of half-size ``point_radius_m`` around each position). An
entry that only touches the target (a floor or wall entry with three Gaussians inside the box) does
not. For each scorable goal LagMemo missed:

* ``not_in_memory``: no entry holds the target;
* ``entry_absent``: an entry holds it, but none of those entries is in the ranked codebook (all were
  dropped, e.g. by the association's minimum-views rule), so no query can return it;
* ``ranked_6_20``: the best holding entry ranks ``top_k + 1`` .. ``near_rank`` (6-20) by cosine with
  the goal embedding;
* ``ranked_beyond_20``: it ranks below ``near_rank``;
* ``mislocated``: a holding entry ranks within ``top_k`` but the predicted location is still beyond
  the success radius.

Ranks are over all kept codebook rows (1 = most similar to the goal).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

REASONS = ("not_in_memory", "entry_absent", "ranked_6_20", "ranked_beyond_20", "mislocated")


def sum_counts(counts) -> dict[str, int]:
    """Reason counts (an iterable of {reason: n} dicts, e.g. one per house) summed, most frequent first."""
    tot: dict[str, int] = {}
    for c in counts:
        for k, v in (c or {}).items():
            tot[k] = tot.get(k, 0) + int(v)
    return dict(sorted(tot.items(), key=lambda kv: -kv[1]))


def goal_boxes(goal, instances: pd.DataFrame | None, margin_m: float, point_radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """World boxes (min [B, 3], max [B, 3]) of a goal's ground-truth instances."""
    lo, hi = [], []
    raw = goal.get("instance_ids", None)
    ids = [] if raw is None else [int(i) for i in np.asarray(raw).reshape(-1)]
    if instances is not None and len(ids) and "box_min" in instances:
        sel = instances[instances["instance_id"].isin(ids)]
        for _, r in sel.iterrows():
            lo.append(np.asarray(r["box_min"], np.float64) - margin_m)
            hi.append(np.asarray(r["box_max"], np.float64) + margin_m)
    if not lo:
        for p in goal["positions"]:
            p = np.asarray(p, np.float64)
            lo.append(p - point_radius_m)
            hi.append(p + point_radius_m)
    return np.asarray(lo).reshape(-1, 3), np.asarray(hi).reshape(-1, 3)


def entries_in_boxes(means: np.ndarray, entry: np.ndarray, box_min: np.ndarray, box_max: np.ndarray,
                     min_gaussians: int, min_share: float = 0.0) -> np.ndarray:
    """Entry ids with at least ``min_gaussians`` Gaussian means [N, 3] inside any box and at least ``min_share``
    of all their Gaussians inside (entry [N], -1 = none)."""
    inside = np.zeros(len(means), dtype=bool)
    for lo, hi in zip(box_min, box_max):
        inside |= np.all((means >= lo) & (means <= hi), axis=1)
    ok = entry >= 0
    e = entry[inside & ok].astype(np.int64)
    if len(e) == 0:
        return np.zeros(0, np.int64)
    counts = np.bincount(e)
    total = np.bincount(entry[ok].astype(np.int64), minlength=len(counts))[:len(counts)]
    share = counts / np.maximum(total, 1)
    return np.flatnonzero((counts >= min_gaussians) & (share >= float(min_share)))


def entry_ranks(embedding: np.ndarray, entry_ids: np.ndarray, entry_features: np.ndarray) -> np.ndarray:
    """1-based rank of every codebook row by cosine with ``embedding`` [D]; returns ranks of ``entry_ids``.

    ``entry_features`` [E, D] is indexed by position; ``entry_ids`` are positions.
    """
    f = entry_features / np.maximum(np.linalg.norm(entry_features, axis=1, keepdims=True), 1e-12)
    e = embedding / max(np.linalg.norm(embedding), 1e-12)
    s = f @ e                                                         # [E]
    order = np.argsort(-s, kind="stable")
    rank = np.empty(len(s), dtype=np.int64)
    rank[order] = np.arange(1, len(s) + 1)
    return rank[entry_ids]


def failure_breakdown(misses: pd.DataFrame, goals: pd.DataFrame, instances: pd.DataFrame | None,
                      means: np.ndarray, entry: np.ndarray, codebook_entry: np.ndarray, codebook_feature: np.ndarray,
                      embeddings: dict, cfg, top_k: int = 5) -> pd.DataFrame:
    """Classify each missed goal (rows of ``misses``: method, goal_id, modality, best_distance_m).

    ``means`` [N, 3] Gaussian means and ``entry`` [N] their codebook entry; ``codebook_entry`` [E] entry id of
    each codebook row and ``codebook_feature`` [E, D] its language feature; ``embeddings`` goal_id -> [D].
    """
    pos_of = {int(e): i for i, e in enumerate(codebook_entry)}
    gidx = goals.set_index("goal_id")
    rows = []
    for _, m in misses.iterrows():
        goal = gidx.loc[m["goal_id"]]
        lo, hi = goal_boxes(goal, instances, cfg.box_margin_m, cfg.point_radius_m)
        holding = entries_in_boxes(means, entry, lo, hi, cfg.min_gaussians, cfg.hold_share)
        ents = [e for e in holding if int(e) in pos_of]
        best_rank = -1
        if not len(holding):
            reason = "not_in_memory"
        elif not ents:
            reason = "entry_absent"
        else:
            emb = embeddings[m["goal_id"]]
            ranks = entry_ranks(np.asarray(emb, np.float64), np.array([pos_of[int(e)] for e in ents]),
                                np.asarray(codebook_feature, np.float64))
            best_rank = int(ranks.min())
            reason = ("mislocated" if best_rank <= top_k else
                      "ranked_6_20" if best_rank <= int(cfg.near_rank) else "ranked_beyond_20")
        rows.append({"method": m["method"], "goal_id": m["goal_id"], "modality": m["modality"], "reason": reason,
                     "n_holding_entries": int(len(holding)), "n_ranked_holding_entries": len(ents),
                     "best_entry_rank": best_rank, "best_distance_m": float(m["best_distance_m"])})
    return pd.DataFrame(rows, columns=["method", "goal_id", "modality", "reason", "n_holding_entries",
                                       "n_ranked_holding_entries", "best_entry_rank", "best_distance_m"])
