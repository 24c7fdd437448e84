"""Live queries in the viewer: the ``localize`` stage's own code on one goal or one free text.

The encoder and the indexes come from :func:`stages.localize.build_queries`; a query goes
through :func:`pipeline.eval.localize.encode_goals` and :func:`~pipeline.eval.localize.query_methods`
(the functions the stage calls), hit or miss through :func:`pipeline.eval.metrics.per_goal_scores`
(the ``score`` stage's). Nothing of the ranking is reimplemented here.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from pipeline.errors import UserError

#: goal_id of a free-text query (never a goal id of a goal set: those are <episode>_<n> or similar)
FREE_TEXT_ID = "__viewer_text__"


@dataclass
class QueryResult:
    goal_id: str
    text: str                   # what was encoded (the goal's query or the free text)
    modality: str
    predictions: pd.DataFrame   # {method, goal_id, rank, x, y, z, score}: localize's columns
    per_goal: pd.DataFrame | None  # score's per-goal rows (success, best_distance_m, best_rank); None for free text
    truth: np.ndarray           # [T, 3] true instance positions (empty for free text / unscorable goals)
    encode_ms: float
    lookup_ms: dict             # method -> ms
    total_ms: float

    def top(self, method: str) -> pd.DataFrame:
        return self.predictions[self.predictions["method"] == method].sort_values("rank")


class QueryEngine:
    """Encoder + indexes built once (as ``localize`` builds them), queried per goal or text."""

    def __init__(self, cfg, arts: dict, goals: pd.DataFrame, top_k: int, radius_m: float):
        from pipeline.eval.localize import one_blas_thread
        from stages.localize import build_queries

        self.cfg, self.arts, self.goals = cfg, arts, goals
        self.top_k, self.radius_m = int(top_k), float(radius_m)
        self.object_template = str(cfg.localize.object_template)
        with one_blas_thread():   # as localize builds and queries them: the same bytes
            self.encoder, self.indexes = build_queries(cfg, arts)
        gart = arts["goals"]
        self.goal_images = gart.zarr("goal_images") if (gart.path / "goal_images.zarr").exists() else None

    @property
    def methods(self) -> list[str]:
        return list(self.indexes)

    def goal(self, goal_id: str) -> pd.Series:
        row = self.goals[self.goals["goal_id"] == goal_id]
        if row.empty:
            raise UserError(f"goal {goal_id!r} is not in the goal set of scene {self.cfg.scene.name}")
        return row.iloc[0]

    def goal_image(self, goal_id: str) -> np.ndarray | None:
        """The RGB image [H, W, 3] u8 of an image goal, else None."""
        g = self.goal(goal_id)
        if g["modality"] != "image" or self.goal_images is None:
            return None
        return np.asarray(self.goal_images["rgb"][int(g["image_index"])])

    def _run(self, goals: pd.DataFrame, images, text: str, scorable: bool) -> QueryResult:
        from pipeline.eval.localize import encode_goals, one_blas_thread, query_methods
        from pipeline.eval.metrics import per_goal_scores

        t0 = time.perf_counter()
        with one_blas_thread():
            enc = encode_goals(goals, images, self.encoder, self.object_template)
            if not enc.goal_ids:
                raise UserError(f"goal {goals.iloc[0]['goal_id']} is not scorable (no instance of it in the house)")
            pred, q = query_methods(self.indexes, enc, self.top_k)
        total = (time.perf_counter() - t0) * 1e3
        g = goals.iloc[0]
        per_goal, truth = None, np.zeros((0, 3))
        if scorable:
            per_goal = per_goal_scores(pred, goals, self.radius_m, self.top_k, self.methods)
            truth = np.asarray([np.asarray(p, np.float64) for p in g["positions"]]).reshape(-1, 3)
        return QueryResult(str(g["goal_id"]), text, str(g["modality"]), pred, per_goal, truth,
                           float(enc.encode_ms[0]), dict(zip(q["method"], q["lookup_ms"])), total)

    def query_goal(self, goal_id: str) -> QueryResult:
        """Query one goal of the house's goal set (object, text or image), scored like ``score`` scores it."""
        from pipeline.eval.localize import goal_text

        g = self.goal(goal_id)
        rows = self.goals[self.goals["goal_id"] == goal_id]
        text = "(image)" if g["modality"] == "image" else goal_text(g, self.object_template)
        scorable = bool(g.get("scorable", True)) and len(g["positions"]) > 0
        return self._run(rows, self.goal_images, text, scorable)

    def query_text(self, text: str) -> QueryResult:
        """Query a free text (encoded as a text goal is: no template); no ground truth, so no hit / miss."""
        text = str(text).strip()
        if not text:
            raise UserError("empty query: type a few words (e.g. 'a red sofa')")
        rows = pd.DataFrame([{"goal_id": FREE_TEXT_ID, "modality": "text", "query": text, "category": None,
                              "scorable": True, "image_index": -1}])
        return self._run(rows, None, text, scorable=False)
