"""Goal localisation: encode every goal, query every method, collect top-k predictions.

No runner import: the ``localize`` stage feeds it artifacts' contents.
An *index* is any object with ``query(embedding [D], top_k) -> (xyz [k, 3], scores [k])``
(``pipeline.memory.query.MemoryIndex``, ``pipeline.baselines.vlmaps.VLMapIndex``), optionally
``candidates(embedding, n, spacing_m)`` (navigation's spaced candidate list). A method's entry in the
``indexes`` dict is an index or a :class:`PerModality` (one index per goal modality, from
``localize.by_modality``): every goal is answered by its modality's index.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from pipeline.errors import UserError

PRED_COLUMNS = ["method", "goal_id", "rank", "x", "y", "z", "score"]


# The columns of goals.parquet a user gives a method: what they would type (query) or show (the goal
# picture, by its image_index). Ground-truth columns (category, positions, instance_ids, split, note)
# are for scoring only and never reach an encoder (tests/eval/test_query_inputs.py).
USER_COLUMNS = ("goal_id", "episode", "subtask", "modality", "query", "image_index", "scorable")


def user_goals(goals: pd.DataFrame) -> pd.DataFrame:
    """The goals table cut to :data:`USER_COLUMNS` (the columns present), the only view encoding sees."""
    return goals[[c for c in USER_COLUMNS if c in goals.columns]].copy()


def goal_text(goal, object_template: str = "{}") -> str:
    """The text encoded for an object goal (``object_template`` on its query words, e.g. "sofa" for a
    couch of the synonym split) or a text goal (its description). Never the catalogue category."""
    if goal["modality"] == "object":
        return object_template.format(str(goal["query"]))
    return str(goal["query"])


@dataclass
class EncodedGoals:
    goal_ids: list          # [G] goal ids, in goals.parquet order (scorable only)
    modality: list          # [G]
    embedding: np.ndarray   # [G, D] f32, L2-normalised
    encode_ms: np.ndarray   # [G] wall time of encoding each goal
    skipped: int            # goals not scorable (skipped, counted)


def encode_goals(goals: pd.DataFrame, goal_images, encoder, object_template: str = "{}",
                 progress: bool = False) -> EncodedGoals:
    """Encode each scorable goal from what a user gives (:func:`user_goals`): object/text goals via
    ``encoder.encode_text`` of :func:`goal_text`; image goals via ``encoder.encode_image`` of the RGB
    picture ``goal_images["rgb"][image_index]`` alone (``depth=None``: GOAT-Core goal pictures are RGB
    only, so the goal view's rendered depth is never read). Only encoders that declare
    ``reads_instance_buffer = True`` (the ground-truth-fed ``sim_vlm`` ablation) get the picture's
    instance buffer; tinyvlm and open_clip do not. The goal's label text (``query`` of an image goal,
    GOAT-Core's label.txt) is not used for image goals."""
    from tqdm import tqdm

    scorable = goals["scorable"].astype(bool).to_numpy() if "scorable" in goals else np.ones(len(goals), bool)
    g = user_goals(goals)[scorable]
    ids, mods, embs, ms = [], [], [], []
    for _, goal in tqdm(g.iterrows(), total=len(g), desc="localize: encode", disable=not progress):
        t0 = time.perf_counter()
        if goal["modality"] in ("object", "text"):
            e = np.asarray(encoder.encode_text([goal_text(goal, object_template)]), dtype=np.float32)[0]
        elif goal["modality"] == "image":
            i = int(goal["image_index"])
            if goal_images is None or i < 0 or i >= goal_images["rgb"].shape[0]:
                raise UserError(f"goal {goal['goal_id']}: image_index {i} not in goal_images.zarr; rerun the goals stage")
            # the goal image's instance buffer only reaches encoders that declare they read it (sim_vlm)
            reads = bool(getattr(encoder, "reads_instance_buffer", False))
            inst = goal_images["instance"][i] if reads and "instance" in goal_images else None
            e = np.asarray(encoder.encode_image(np.asarray(goal_images["rgb"][i]),
                                                instance=None if inst is None else np.asarray(inst), depth=None),
                           dtype=np.float32).reshape(-1)
        else:
            raise UserError(f"goal {goal['goal_id']}: unknown modality {goal['modality']!r} (expected object/text/image)")
        ms.append((time.perf_counter() - t0) * 1e3)
        n = np.linalg.norm(e)
        embs.append(e / n if n > 0 else e)
        ids.append(goal["goal_id"])
        mods.append(goal["modality"])
    dim = getattr(encoder, "dim", embs[0].shape[0] if embs else 0)
    emb = np.stack(embs).astype(np.float32) if embs else np.zeros((0, dim), np.float32)
    return EncodedGoals(ids, mods, emb, np.asarray(ms, dtype=np.float64), int((~scorable).sum()))


def one_blas_thread():
    """Context manager: one BLAS thread for goal encoding and index look-ups. OpenBLAS splits a matrix
    product differently by thread count, which moved a VLMaps score by one ulp between 1 and 2 threads;
    ``localize`` and the viewer both query under it so that their results are the same bytes."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


class PerModality:
    """One method's indexes by goal modality (``localize.by_modality``): ``indexes`` {modality: index}
    (modalities with the same query setting share one index object), ``settings`` {modality: the query
    config as a dict}."""

    def __init__(self, indexes: dict, settings: dict):
        self.indexes = dict(indexes)
        self.settings = dict(settings)

    def for_modality(self, modality: str):
        if modality not in self.indexes:
            raise UserError(f"localize: no query setting for goal modality {modality!r} "
                            f"(known: {', '.join(self.indexes)})")
        return self.indexes[modality]


def index_for(index, modality: str):
    """The index that answers a goal of ``modality``: its modality's for a :class:`PerModality`, else itself."""
    return index.for_modality(modality) if isinstance(index, PerModality) else index


def query_methods(indexes: dict, enc: EncodedGoals, top_k: int = 5, progress: bool = False) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Query every index with every goal embedding (each goal with its modality's index, :func:`index_for`).

    Returns (predictions {method, goal_id, rank 1..k, x, y, z, score},
    queries {goal_id, modality, method, encode_ms, lookup_ms}: one row per goal and method).
    """
    from tqdm import tqdm

    preds, qrows = [], []
    for method, index in indexes.items():
        for gi in tqdm(range(len(enc.goal_ids)), desc=f"localize: {method}", disable=not progress):
            t0 = time.perf_counter()
            xyz, scores = index_for(index, enc.modality[gi]).query(enc.embedding[gi], top_k=top_k)
            lookup = (time.perf_counter() - t0) * 1e3
            xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)[:top_k]
            scores = np.asarray(scores, dtype=np.float64).reshape(-1)[:top_k]
            for r in range(len(xyz)):
                preds.append((method, enc.goal_ids[gi], r + 1, *xyz[r], scores[r]))
            qrows.append((enc.goal_ids[gi], enc.modality[gi], method, float(enc.encode_ms[gi]), lookup))
    pred = pd.DataFrame(preds, columns=PRED_COLUMNS).astype(
        {"rank": "int32", "x": "float32", "y": "float32", "z": "float32", "score": "float32"})
    q = pd.DataFrame(qrows, columns=["goal_id", "modality", "method", "encode_ms", "lookup_ms"])
    return pred, q


def candidate_list(index, embedding, n: int, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``n`` locations [n', 3] with ground-plane (x, z) positions at least ``spacing_m`` apart, and
    scores [n'], best first: the index's own ``candidates`` walk (further down its ranking than the
    top-k), or, for an index without one (the autoencoder ablation), its top-n spaced the same way."""
    from pipeline.memory.ranking import spaced_top_k

    if hasattr(index, "candidates"):
        xyz, scores = index.candidates(embedding, n=int(n), spacing_m=float(spacing_m))
    else:
        xyz, scores = index.query(embedding, top_k=int(n))
        xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
        pick = spaced_top_k(np.arange(len(xyz)), xyz, int(n), float(spacing_m))
        xyz, scores = xyz[pick], np.asarray(scores).reshape(-1)[pick]
    return np.asarray(xyz, np.float64).reshape(-1, 3)[:n], np.asarray(scores, np.float64).reshape(-1)[:n]


def query_candidates(indexes: dict, enc: EncodedGoals, n: int = 5, spacing_m: float = 1.0,
                     progress: bool = False) -> pd.DataFrame:
    """Navigation's candidate lists (``candidates.parquet``, the columns of ``predictions.parquet``): per method
    and goal, :func:`candidate_list` of the goal's modality index, ranks 1..n'."""
    from tqdm import tqdm

    rows = []
    for method, index in indexes.items():
        for gi in tqdm(range(len(enc.goal_ids)), desc=f"localize: {method} candidates", disable=not progress):
            xyz, scores = candidate_list(index_for(index, enc.modality[gi]), enc.embedding[gi], n, spacing_m)
            for r in range(len(xyz)):
                rows.append((method, enc.goal_ids[gi], r + 1, *xyz[r], scores[r]))
    return pd.DataFrame(rows, columns=PRED_COLUMNS).astype(
        {"rank": "int32", "x": "float32", "y": "float32", "z": "float32", "score": "float32"})


def lagmemo_method_name(memory_attrs: dict, reconstruct_keyframes: bool | None = None) -> str:
    """``lagmemo`` plus ``-no-keyframes`` (keyframe retrieval off), ``-autoencoder`` (autoencoder quantizer)
    and ``-<label>`` (``memory.label``, set by ablation variants)."""
    name = "lagmemo"
    kf = memory_attrs.get("keyframes", reconstruct_keyframes)
    if kf is not None and not bool(kf):
        name += "-no-keyframes"
    if str(memory_attrs.get("quantizer", "codebook")) == "autoencoder":
        name += "-autoencoder"
    if memory_attrs.get("label"):
        name += f"-{memory_attrs['label']}"
    return name
