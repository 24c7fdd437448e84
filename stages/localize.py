"""Stage `localize`: encode every goal and query LagMemo's memory and the VLMaps grid.

Each goal is answered with its modality's query setting (``localize.by_modality``). Writes
``predictions.parquet`` (top-k per method and goal; what ``score`` reads), ``candidates.parquet``
(the same columns: navigation's ``nav_candidates`` per method and goal, ground-plane positions at
least ``candidate_spacing_m`` apart whenever the map holds that many), ``queries.parquet``,
``goal_embeddings.parquet``; attrs: per method and modality the query settings, the mean number of
candidates per goal.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from pipeline.baselines.vlmaps import VLMapIndex
from pipeline.baselines.vlmaps.query import query_config
from pipeline.errors import UserError
from pipeline.eval.config import validate_localize
from pipeline.eval.config import MODALITIES, modality_query
from pipeline.eval.localize import (PerModality, encode_goals, lagmemo_method_name, one_blas_thread, query_candidates,
                                    query_methods)
from pipeline.runner import StageContext, StageSpec

# The query settings of both methods (localize.lagmemo, localize.vlmaps) are part of this stage's config and
# key only: a query sweep recomputes localize and score, never the memory or the grid.
SPEC = StageSpec(name="localize", version=3, inputs=("memory", "vlmaps", "goals", "explore"),
                 config=("localize", "perception"))


def preflight(cfg) -> None:
    """Before any stage runs: valid localize values; the goal encoder's weights on disk."""
    validate_localize(cfg.localize)


def external_files(cfg) -> list:
    """The goal encoder's local weight files (real backends) enter the key."""
    from omegaconf import OmegaConf

    from pipeline.perception import check_weights

    return check_weights(OmegaConf.to_container(cfg.perception, resolve=True))


def _instances(explore):
    return explore.table("instances") if (explore.path / "instances.parquet").exists() else None


def build_queries(cfg, inputs) -> tuple:
    """(goal encoder, {method name: :class:`~pipeline.eval.localize.PerModality` index}) of the ``localize``
    config ``cfg`` (groups localize, perception) over the artifacts ``inputs`` (memory, vlmaps, explore):
    what :func:`run` queries, also used by the viewer. Each goal modality gets its query setting
    (:func:`pipeline.eval.config.modality_query`); modalities with the same setting share one index."""
    import dataclasses
    import json

    from pipeline.memory.query import MemoryIndex
    from pipeline.perception import build_encoder, reads_ground_truth

    memory, vlmaps, explore = (inputs[n] for n in ("memory", "vlmaps", "explore"))
    gt = reads_ground_truth(encoder=cfg.perception.encoder)   # only gt-fed ablation encoders read instances
    encoder = build_encoder(cfg.perception, instances=_instances(explore) if gt else None)
    indexes, vocab_emb = {}, {}
    for m in cfg.localize.methods:
        if m not in ("lagmemo", "vlmaps"):
            raise UserError(f"localize.methods: unknown method {m!r}; choose from lagmemo, vlmaps")
        built, per, settings = {}, {}, {}
        for mod in MODALITIES:
            q = modality_query(cfg.localize, m, mod)
            settings[mod] = dataclasses.asdict(q)
            key = json.dumps(settings[mod], sort_keys=True, default=str)
            if key not in built:
                if m == "lagmemo":
                    built[key] = MemoryIndex.from_artifact(memory, q)
                else:
                    qcfg = query_config(q)
                    vocab = None
                    if qcfg.mode != "threshold" and qcfg.vocabulary:
                        words = tuple(qcfg.vocabulary)
                        if words not in vocab_emb:
                            vocab_emb[words] = encoder.encode_text(list(words))
                        vocab = vocab_emb[words]
                    built[key] = VLMapIndex.from_artifact(vlmaps, qcfg, vocab)
            per[mod] = built[key]
        name = lagmemo_method_name(memory.attrs) if m == "lagmemo" else "vlmaps"
        indexes[name] = PerModality(per, settings)
    return encoder, indexes


def run(ctx: StageContext) -> dict:
    with one_blas_thread():   # the same bytes for any thread count
        return _run(ctx)


def _run(ctx: StageContext) -> dict:
    cfg = ctx.cfg.localize
    goals_art = ctx.inputs["goals"]
    encoder, indexes = build_queries(ctx.cfg, ctx.inputs)
    goals = goals_art.table("goals")
    gimg = goals_art.zarr("goal_images") if (goals_art.path / "goal_images.zarr").exists() else None
    enc = encode_goals(goals, gimg, encoder, str(cfg.object_template), progress=ctx.progress)
    pred, queries = query_methods(indexes, enc, int(cfg.top_k), progress=ctx.progress)
    cand = query_candidates(indexes, enc, int(cfg.nav_candidates), float(cfg.candidate_spacing_m), progress=ctx.progress)
    ctx.out.write_table("predictions", pred)
    ctx.out.write_table("candidates", cand)
    ctx.out.write_table("queries", queries)
    d = enc.embedding.shape[1]
    ctx.out.write_table("goal_embeddings", pa.table({
        "goal_id": pa.array(enc.goal_ids, pa.string()),
        "embedding": pa.FixedSizeListArray.from_arrays(pa.array(enc.embedding.reshape(-1), pa.float32()), d),
    }))
    lookup = {m: round(float(queries.loc[queries["method"] == m, "lookup_ms"].mean()), 3) if len(queries) else None
              for m in indexes}
    ctx.out.attrs.update({
        "methods": list(indexes), "n_goals": len(enc.goal_ids), "n_skipped": enc.skipped, "top_k": int(cfg.top_k),
        "encoder": getattr(encoder, "name", type(encoder).__name__),
        "mean_encode_ms": round(float(np.mean(enc.encode_ms)), 3) if len(enc.encode_ms) else None,
        "mean_lookup_ms": lookup,
        "query_settings": {m: idx.settings for m, idx in indexes.items()},
        "nav_candidates": int(cfg.nav_candidates), "candidate_spacing_m": float(cfg.candidate_spacing_m),
        "mean_candidates": {m: round(float(cand[cand["method"] == m].groupby("goal_id").size()
                                           .reindex(enc.goal_ids, fill_value=0).mean()), 3) if enc.goal_ids else None
                            for m in indexes},
    })
    return {"n_goals": len(enc.goal_ids), "n_skipped": enc.skipped, "mean_lookup_ms": lookup}
