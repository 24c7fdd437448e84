"""Ranking helpers shared by both memory indexes (:mod:`pipeline.memory.query` codebook index and the
:mod:`pipeline.memory.autoencoder` ablation): goal-embedding check and distinct top-k on the ground plane.

Kept apart so that imports run one way (query -> autoencoder -> ranking; neither imports the other back).
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import UserError

GROUND = (0, 2)   # world x, z: the ground plane (y is up)


def _greedy(order: np.ndarray, locations: np.ndarray, k: int, too_close) -> tuple[list[int], list[int]]:
    """(chosen, skipped) indices walking ``order`` (best first): an index is skipped when ``too_close(d)`` holds
    for its ground-plane distance d to the nearest already chosen one; stops at k chosen."""
    chosen: list[int] = []
    skipped: list[int] = []
    g = np.asarray(locations)[:, GROUND]
    for i in order:
        if len(chosen) == k:
            break
        if chosen and too_close(np.min(np.linalg.norm(g[chosen] - g[i], axis=1))):
            skipped.append(int(i))
            continue
        chosen.append(int(i))
    return chosen, skipped


def distinct_top_k(order: np.ndarray, locations: np.ndarray, k: int, radius: float) -> np.ndarray:
    """Greedy selection of k indices from ``order`` (best first) with ground-plane spacing > radius; when
    fewer than k are that far apart, the skipped ones fill the remaining slots (the query's top-k)."""
    if radius <= 0 or len(order) <= 1:
        return order[:k]
    chosen, skipped = _greedy(order, locations, k, lambda d: d <= radius)
    if len(chosen) < k:
        chosen += skipped[: k - len(chosen)]
    return np.asarray(chosen, dtype=np.int64)


def spaced_top_k(order: np.ndarray, locations: np.ndarray, k: int, spacing: float) -> np.ndarray:
    """Up to k indices from ``order`` (best first) whose ground-plane positions are pairwise at least
    ``spacing`` apart; never filled with closer ones, so fewer than k only when the ranking holds fewer
    (navigation's candidate lists, ``localize.nav_candidates``)."""
    chosen, _ = _greedy(order, locations, k, lambda d: d < spacing)
    return np.asarray(chosen, dtype=np.int64)


def as_query(embedding, dim: int) -> np.ndarray:
    q = np.asarray(embedding, dtype=np.float32).reshape(-1)
    if q.shape[0] != dim:
        raise UserError(f"memory query: embedding has {q.shape[0]} dims but the memory's language features have {dim}; "
                        "use the same perception encoder for the memory and the goals")
    n = float(np.linalg.norm(q))
    if not np.isfinite(n) or n == 0:
        raise UserError("memory query: the goal embedding is zero or not finite; check the goal's encoder input")
    return q / n
