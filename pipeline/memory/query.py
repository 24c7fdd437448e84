"""Goal look-up in the language memory: embedding -> top-k world locations.

Public API (used by the ``localize`` stage)::

    index = MemoryIndex.from_artifact(memory_artifact, cfg.localize.lagmemo)
    xyz, scores = index.query(embedding, top_k=5)   # [k, 3] float32 world, [k] float32

The query settings (``localize.lagmemo``, :class:`pipeline.memory.config.QueryConfig`) are applied
here, at query time, never at build time: the memory artifact stores no query setting, so a sweep
over them reuses the memory.

``from_artifact`` picks the index type from the artifact's ``quantizer`` attr:

* ``codebook`` (LagMemo): cosine similarity of the goal embedding with every kept
  entry's language feature; entries ranked by it; location = the entry's centroid (mean of
  its Gaussians with opacity >= ``min_opacity``, from ``features.zarr``: entry, means, opacity).
* ``autoencoder`` (ablation): per-Gaussian similarity of the decoded latent; the
  highest-scoring Gaussians are clustered on the ground plane and the clusters ranked.

Distinct locations (a rule beyond the paper, ``nms_radius`` > 0): walking
down the ranking, a candidate whose location lies within ``nms_radius`` metres
(ground plane x, z) of an already chosen one is skipped, so one object split
across several entries cannot take all k slots; skipped candidates fill the
remaining slots only if fewer than k distinct ones exist. ``nms_radius = 0`` is
the paper's plain top-k.
"""

from __future__ import annotations

import numpy as np
import torch

from pipeline.errors import UserError
from pipeline.memory.config import QueryConfig
from pipeline.memory.ranking import GROUND, as_query, distinct_top_k, spaced_top_k


def query_config(node=None) -> QueryConfig:
    """A :class:`QueryConfig` from ``localize.lagmemo`` (an OmegaConf node, a dict, the dataclass or None
    for the defaults); unknown keys are errors."""
    if isinstance(node, QueryConfig):
        return node
    from omegaconf import OmegaConf

    base = OmegaConf.structured(QueryConfig)
    if node is not None:
        try:
            base = OmegaConf.merge(base, node)
        except Exception as e:  # omegaconf's ConfigKeyError / ValidationError
            raise UserError(f"bad localize.lagmemo config: {e}; see pipeline/memory/config.py QueryConfig") from None
    return OmegaConf.to_object(base)

class MemoryIndex:
    """LagMemo codebook index: one language feature and one location per kept entry."""

    quantizer = "codebook"

    def __init__(self, features: np.ndarray, locations: np.ndarray, nms_radius: float = 0.0,
                 entries: np.ndarray | None = None):
        self.features = np.ascontiguousarray(features, dtype=np.float32)     # [E, D], rows L2-normalised
        self.locations = np.ascontiguousarray(locations, dtype=np.float32)   # [E, 3] world
        self.entries = np.arange(len(self.features)) if entries is None else np.asarray(entries)
        self.nms_radius = float(nms_radius)
        if len(self.features) == 0:
            raise UserError("memory index is empty: no codebook entry was matched in >= min_occupancy views; "
                            "lower memory.association.min_occupancy or memory.association.threshold")

    @property
    def dim(self) -> int:
        return int(self.features.shape[1])

    @staticmethod
    def from_artifact(art, qcfg=None) -> "MemoryIndex":
        """Open the index of a ``memory`` artifact (either quantizer) under the query config ``qcfg``
        (``localize.lagmemo``: a node, dict or :class:`QueryConfig`; None = its defaults)."""
        qcfg = query_config(qcfg)
        quantizer = art.attrs.get("quantizer", "codebook")
        if quantizer == "autoencoder":
            from pipeline.memory.autoencoder import AutoencoderIndex   # (autoencoder imports ranking, not query)
            return AutoencoderIndex.from_artifact(art, qcfg)
        if quantizer != "codebook":
            raise UserError(f"memory artifact {art.path} has unknown quantizer {quantizer!r}; rerun the memory stage")
        cb = art.arrow("codebook")
        keep = np.asarray(cb.column("keep").to_numpy(zero_copy_only=False), dtype=bool) if "keep" in cb.column_names \
            else np.ones(cb.num_rows, dtype=bool)
        feats = np.asarray(cb.column("feature").combine_chunks().flatten().to_numpy(zero_copy_only=False), dtype=np.float32)
        feats = feats.reshape(cb.num_rows, -1)
        entries = np.asarray(cb.column("entry").to_numpy(zero_copy_only=False)).astype(np.int64)
        fz = art.zarr("features")
        entry = np.asarray(fz["entry"][:]).astype(np.int64)                     # [N]
        n_e = int(max(entries.max(initial=-1), entry.max(initial=-1))) + 1
        loc = entry_locations(torch.from_numpy(entry), torch.from_numpy(np.asarray(fz["means"][:], np.float32)),
                              torch.from_numpy(np.asarray(fz["opacity"][:], np.float32)), n_e,
                              float(qcfg.min_opacity), str(qcfg.location), float(qcfg.mode_cell_m))
        cent = loc[entries]                                                      # [E, 3] world
        norms = np.linalg.norm(feats, axis=1, keepdims=True)
        keep &= norms[:, 0] > 0
        feats = feats / np.maximum(norms, 1e-12)
        keep &= np.isfinite(cent).all(1)
        return MemoryIndex(feats[keep], cent[keep], float(qcfg.nms_radius), entries[keep])

    def scores(self, embedding) -> np.ndarray:
        """Cosine similarity [E] of the goal embedding with every entry."""
        return self.features @ as_query(embedding, self.dim)

    def query(self, embedding, top_k: int = 5) -> tuple[np.ndarray, np.ndarray]:
        """Top-k locations [k, 3] float32 (world) and scores [k] float32 for a goal embedding [D]."""
        s = self.scores(embedding)
        order = np.argsort(-s, kind="stable")
        pick = distinct_top_k(order, self.locations, top_k, self.nms_radius)
        return self.locations[pick].copy(), s[pick].astype(np.float32)

    def candidates(self, embedding, n: int = 5, spacing_m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Navigation's candidate list: walking down the whole entry ranking, up to ``n`` entry locations
        [n', 3] with ground-plane positions at least ``spacing_m`` apart, and their scores [n'] (best first;
        n' < n only when the memory holds fewer such locations)."""
        s = self.scores(embedding)
        pick = spaced_top_k(np.argsort(-s, kind="stable"), self.locations, int(n), float(spacing_m))
        return self.locations[pick].copy(), s[pick].astype(np.float32)


def entry_locations(entry: torch.Tensor, means: torch.Tensor, opacity: torch.Tensor, n_entries: int,
                    min_opacity: float = 0.1, rule: str = "mean", cell_m: float = 0.5) -> np.ndarray:
    """Location [E, 3] of every entry from its Gaussians (entry [N], means [N, 3] world, opacity [N]).

    ``mean`` (paper): mean position of the entry's Gaussians with opacity >= min_opacity (all of
    them if none passes). ``mode``: the ground-plane cell of side ``cell_m`` holding most of those
    Gaussians, then the mean of the Gaussians in it and its 8 neighbours, so an entry made of two
    separate pieces is located on its larger piece rather than between them. NaN where empty.
    """
    if rule not in ("mean", "mode"):
        raise UserError(f"localize.lagmemo.location must be mean or mode, got {rule!r}")
    e = entry.numpy()
    m = means.numpy().astype(np.float64)
    strong = opacity.numpy() >= min_opacity
    out = np.full((n_entries, 3), np.nan, dtype=np.float64)
    ok = e >= 0
    order = np.argsort(e[ok], kind="stable")
    idx_all = np.nonzero(ok)[0][order]
    bounds = np.searchsorted(e[idx_all], np.arange(n_entries + 1))
    for k in range(n_entries):
        idx = idx_all[bounds[k]: bounds[k + 1]]
        if len(idx) == 0:
            continue
        s = idx[strong[idx]]
        pts = m[s] if len(s) else m[idx]
        if rule == "mode" and len(pts) > 1:
            cell = np.floor(pts[:, GROUND] / cell_m).astype(np.int64)
            uniq, inv, cnt = np.unique(cell, axis=0, return_inverse=True, return_counts=True)
            best = uniq[np.argmax(cnt)]
            near = np.all(np.abs(cell - best) <= 1, axis=1)
            pts = pts[near]
        out[k] = pts.mean(0)
    return out.astype(np.float32)
