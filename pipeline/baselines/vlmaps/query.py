"""Querying the VLMaps grid: cosine heat map -> components -> top-k locations.

Rule (documented because the paper's top-5 ranking for VLMaps is not public)
---------------------------------------------------------------------------
1. Heat map: cosine similarity between the goal embedding and every cell
   with weight > 0 (cells never observed have no score).
2. Smoothing: normalised Gaussian convolution over observed cells
   (``smooth(h * m) / smooth(m)``, ``m`` = observed mask), sigma
   ``smooth_sigma_cells`` (VLMaps smooths its mask with sigma 0.8 cells).
3. Threshold: keep observed cells with smoothed score
   ``>= max(peak - margin, threshold_floor)``, close the kept mask
   (``closing_iters``, as VLMaps does), label connected components and drop
   those under ``min_component_cells``.
4. If fewer than ``top_k`` components survive, the margin is widened by
   ``margin_growth`` up to ``margin_steps`` times. At a wider margin the
   cells within ``exclusion_m`` of an accepted component are removed before
   labelling, so that what is left are new regions (not the accepted ones,
   grown); each new component there is accepted.
5. Ranking: components by their peak smoothed score, highest first (ties:
   larger area first). Score returned = that peak.
6. Location: the centre of the component's bounding box on the grid
   (VLMaps' ``get_segment_islands_pos`` rule), at the mean top-surface
   height of its observed cells.

``mode=labels`` (VLMaps' original query): the label set is the goal plus ``vocabulary`` (their
text embeddings, from the same encoder, are given to the index); vocabulary words within
``same_label_cos`` of the goal embedding are dropped (they name the goal). Each observed cell takes
the label of its highest cosine; the goal's cells are closed (``closing_iters``), split into
connected components (specks under ``min_component_cells`` dropped) and ranked and located as in
steps 5-6 (peak = the component's highest goal cosine).

``mode=contrast``: per cell, goal cosine minus the best vocabulary cosine, smoothed as in step 2;
then greedy peak picking: the highest remaining cell, cells within ``peak_spacing_m`` of it
suppressed, ``top_k`` times. Location = the peak cell at its top-surface height.
"""

from __future__ import annotations

import sys

import numpy as np
from scipy import ndimage

from pipeline.baselines.config import QUERY_MODES, VLMapsQueryConfig
from pipeline.baselines.vlmaps.build import cell_to_world
from pipeline.errors import UserError


def _normalise(x: np.ndarray, axis: int = -1) -> np.ndarray:
    n = np.linalg.norm(x, axis=axis, keepdims=True)
    return x / np.maximum(n, 1e-12)


def smooth_heat(heat: np.ndarray, observed: np.ndarray, sigma: float) -> np.ndarray:
    """Normalised Gaussian smoothing of ``heat`` [Gz, Gx] over ``observed`` cells; NaN elsewhere."""
    h = np.where(observed, heat, 0.0).astype(np.float64)
    if sigma <= 0:
        return np.where(observed, h, np.nan)
    m = observed.astype(np.float64)
    num = ndimage.gaussian_filter(h, sigma, mode="constant", truncate=3.0)
    den = ndimage.gaussian_filter(m, sigma, mode="constant", truncate=3.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / den
    return np.where(observed, out, np.nan)


def components_from_heat(smoothed: np.ndarray, cfg: VLMapsQueryConfig, top_k: int, cell_m: float = 0.05) -> list[dict]:
    """Components of a smoothed heat map (NaN = unobserved), ranked per the module rule.

    Each component: ``{"cells": (iz [n], ix [n]), "peak": float, "area": int, "centre_izx": (cz, cx)}``.
    """
    observed = np.isfinite(smoothed)
    if not observed.any():
        return []
    s = np.where(observed, smoothed, -np.inf)
    peak = float(s.max())
    structure = ndimage.generate_binary_structure(2, int(cfg.connectivity))
    accepted: list[dict] = []
    taken = np.zeros(s.shape, dtype=bool)
    margin = float(cfg.threshold_margin)
    for step in range(int(cfg.margin_steps) + 1):
        thr = max(peak - margin, float(cfg.threshold_floor))
        keep = s >= thr
        if cfg.closing_iters > 0:
            keep = ndimage.binary_closing(keep, structure=structure, iterations=int(cfg.closing_iters)) | keep
        if taken.any():   # cells within exclusion_m of an accepted component (Euclidean, in metres)
            keep &= ndimage.distance_transform_edt(~taken) * cell_m > float(cfg.exclusion_m)
        lab, n = ndimage.label(keep, structure=structure)
        if n:
            flat = lab.ravel()
            sel = flat > 0
            sizes = np.bincount(flat, minlength=n + 1)
            peaks = np.full(n + 1, -np.inf)                   # peak smoothed score per component
            np.maximum.at(peaks, flat[sel], s.ravel()[sel])
            for c, sl in enumerate(ndimage.find_objects(lab), start=1):
                if sl is None or sizes[c] < cfg.min_component_cells or not np.isfinite(peaks[c]):
                    continue
                iz, ix = np.nonzero(lab[sl] == c)
                iz, ix = iz + sl[0].start, ix + sl[1].start
                accepted.append({
                    "cells": (iz, ix),
                    "peak": float(peaks[c]),
                    "area": int(sizes[c]),
                    "centre_izx": ((iz.min() + iz.max()) / 2.0, (ix.min() + ix.max()) / 2.0),
                })
                taken[iz, ix] = True
        if len(accepted) >= top_k or thr <= cfg.threshold_floor:
            break
        margin *= float(cfg.margin_growth)
    accepted.sort(key=lambda c: (-c["peak"], -c["area"]))
    return accepted[:top_k]


def pick_peaks(score: np.ndarray, spacing_cells: float, top_k: int) -> list[tuple[int, int]]:
    """Greedy peaks of ``score`` [Gz, Gx] (NaN = unobserved): the best cell, then the best cell farther
    than ``spacing_cells`` (Euclidean, cells) from every chosen one, up to ``top_k``; (iz, ix) each."""
    iz, ix = np.nonzero(np.isfinite(score))
    order = np.argsort(-score[iz, ix], kind="stable")
    iz, ix = iz[order], ix[order]
    alive = np.ones(len(iz), bool)
    out: list[tuple[int, int]] = []
    while len(out) < top_k and alive.any():
        j = int(np.argmax(alive))                       # first alive = best remaining
        out.append((int(iz[j]), int(ix[j])))
        alive &= (iz - iz[j]) ** 2 + (ix - ix[j]) ** 2 > spacing_cells ** 2
    return out


def label_components(goal_cells: np.ndarray, goal_heat: np.ndarray, cfg: VLMapsQueryConfig,
                     top_k: int) -> list[dict]:
    """Connected regions of the cells labelled as the goal, ``goal_cells`` [Gz, Gx] bool, ranked by their
    peak ``goal_heat`` (ties: larger area); same dict layout as :func:`components_from_heat`."""
    structure = ndimage.generate_binary_structure(2, int(cfg.connectivity))
    keep = goal_cells
    if cfg.closing_iters > 0 and keep.any():
        keep = ndimage.binary_closing(keep, structure=structure, iterations=int(cfg.closing_iters)) | keep
    keep &= np.isfinite(goal_heat)
    lab, n = ndimage.label(keep, structure=structure)
    comps = []
    for c, sl in enumerate(ndimage.find_objects(lab), start=1):
        if sl is None:
            continue
        iz, ix = np.nonzero(lab[sl] == c)
        if len(iz) < cfg.min_component_cells:
            continue
        iz, ix = iz + sl[0].start, ix + sl[1].start
        comps.append({"cells": (iz, ix), "peak": float(goal_heat[iz, ix].max()), "area": int(len(iz)),
                      "centre_izx": ((iz.min() + iz.max()) / 2.0, (ix.min() + ix.max()) / 2.0)})
    comps.sort(key=lambda c: (-c["peak"], -c["area"]))
    return comps[:top_k]


def query_config(node=None) -> VLMapsQueryConfig:
    """A :class:`VLMapsQueryConfig` from ``localize.vlmaps`` (an OmegaConf node, a dict, the dataclass or None
    for the defaults)."""
    if node is None or isinstance(node, VLMapsQueryConfig):
        return node if node is not None else VLMapsQueryConfig()
    from omegaconf import OmegaConf

    d = OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else dict(node)
    return VLMapsQueryConfig(**d)


class VLMapIndex:
    """Query interface of a built VLMaps grid, same return shape as ``MemoryIndex.query``.

    ``vocabulary`` [L, D]: embeddings of ``cfg.vocabulary`` (needed by ``mode=labels`` / ``contrast``).
    """

    def __init__(self, feature: np.ndarray, weight: np.ndarray, height: np.ndarray, origin_xz, cell_m: float,
                 cfg: VLMapsQueryConfig | None = None, vocabulary: np.ndarray | None = None):
        feature = np.asarray(feature)
        if feature.ndim != 3 or feature.shape[:2] != np.asarray(weight).shape:
            raise UserError(f"vlmaps grid: feature {feature.shape} and weight {np.asarray(weight).shape} disagree; rebuild the vlmaps stage")
        self.shape = feature.shape[:2]
        self.dim = feature.shape[2]
        self.observed = np.asarray(weight) > 0                        # [Gz, Gx]
        self._cells = np.nonzero(self.observed)                         # (iz [n], ix [n])
        self._feat = _normalise(feature[self._cells].astype(np.float32))  # [n, D] unit rows
        self.height = np.asarray(height, dtype=np.float32)
        self.origin_xz = (float(origin_xz[0]), float(origin_xz[1]))
        self.cell_m = float(cell_m)
        self.cfg = cfg if cfg is not None else VLMapsQueryConfig()
        if self.cfg.mode not in QUERY_MODES:
            raise UserError(f"localize.vlmaps.mode={self.cfg.mode!r}: choose from {', '.join(QUERY_MODES)}")
        self._vocab = self._vocab_cos = None
        if self.cfg.mode != "threshold":
            if vocabulary is None or len(vocabulary) == 0:
                raise UserError(f"localize.vlmaps.mode={self.cfg.mode}: needs the embeddings of localize.vlmaps.vocabulary "
                                "(non-empty); set the vocabulary or use mode=threshold")
            self._vocab = _normalise(np.asarray(vocabulary, dtype=np.float32).reshape(len(vocabulary), -1))  # [L, D]
            if self._vocab.shape[1] != self.dim:
                raise UserError(f"vlmaps query: vocabulary embeddings have {self._vocab.shape[1]} dims, grid {self.dim}")
            self._vocab_cos = self._feat @ self._vocab.T                                       # [n, L]

    @classmethod
    def from_artifact(cls, art, cfg=None, vocabulary: np.ndarray | None = None) -> "VLMapIndex":
        """Open the ``grid.zarr`` of a ``vlmaps`` artifact. ``cfg``: the query config (``localize.vlmaps``;
        default: :class:`VLMapsQueryConfig`'s defaults). The grid stores no query settings."""
        g = art.zarr("grid")
        attrs = art.attrs
        cfg = query_config(cfg)
        return cls(np.asarray(g["feature"][:]), np.asarray(g["weight"][:]), np.asarray(g["height"][:]),
                   attrs["origin_xz"], attrs["cell_m"], cfg, vocabulary)

    def heat_map(self, embedding: np.ndarray) -> np.ndarray:
        """Cosine of ``embedding`` [D] against every observed cell, [Gz, Gx] (NaN where unobserved)."""
        e = np.asarray(embedding, dtype=np.float32).reshape(-1)
        if e.shape[0] != self.dim:
            raise UserError(f"vlmaps query: embedding has {e.shape[0]} dims but the grid has {self.dim}; use the perception encoder the grid was built with")
        heat = np.full(self.shape, np.nan, dtype=np.float64)
        heat[self._cells] = self._feat @ _normalise(e)
        return heat

    def best_other(self, embedding: np.ndarray) -> np.ndarray:
        """Per observed cell, the best cosine over the vocabulary words that do not name the goal, [Gz, Gx]
        (NaN unobserved; -inf where every word names the goal)."""
        e = _normalise(np.asarray(embedding, dtype=np.float32).reshape(-1))
        other = self._vocab @ e < float(self.cfg.same_label_cos)                              # [L]
        out = np.full(self.shape, np.nan, dtype=np.float64)
        out[self._cells] = self._vocab_cos[:, other].max(1) if other.any() else -np.inf
        return out

    def _ranked(self, embedding: np.ndarray, top_k: int) -> tuple[list[dict], np.ndarray]:
        """(the mode's components, ranked, at most ``top_k``; the map the mode ranks cells on [Gz, Gx]: the goal
        cosine smoothed as the mode smooths it (threshold: smoothed; labels: raw; contrast: the smoothed
        goal-minus-vocabulary contrast, on which its peaks are picked))."""
        heat = self.heat_map(embedding)
        if self.cfg.mode == "contrast":
            sm = smooth_heat(heat - self.best_other(embedding), self.observed, float(self.cfg.smooth_sigma_cells))
            peaks = pick_peaks(sm, float(self.cfg.peak_spacing_m) / self.cell_m, int(top_k))
            comps = [{"cells": (np.array([iz]), np.array([ix])), "peak": float(sm[iz, ix]), "centre_izx": (iz, ix)}
                     for iz, ix in peaks]
            return comps, sm
        if self.cfg.mode == "labels":
            return label_components(heat > self.best_other(embedding), heat, self.cfg, int(top_k)), heat
        sm = smooth_heat(heat, self.observed, float(self.cfg.smooth_sigma_cells))
        return components_from_heat(sm, self.cfg, int(top_k), self.cell_m), sm

    def _locate(self, comps: list[dict]) -> tuple[np.ndarray, np.ndarray]:
        """World positions [k, 3] f32 (bounding-box centre at the mean top-surface height) and peaks [k] f32."""
        xyz = np.zeros((len(comps), 3), dtype=np.float32)
        scores = np.zeros(len(comps), dtype=np.float32)
        for i, c in enumerate(comps):
            x, z = cell_to_world(np.array([c["centre_izx"]]), self.origin_xz, self.cell_m)[0]
            hs = self.height[c["cells"]]
            hs = hs[np.isfinite(hs)]
            xyz[i] = (x, float(hs.mean()) if len(hs) else np.nan, z)
            scores[i] = c["peak"]
        return xyz, scores

    def query(self, embedding: np.ndarray, top_k: int = 5) -> tuple[np.ndarray, np.ndarray]:
        """Top-k goal locations: (xyz [k', 3] f32 world metres, scores [k'] f32), k' <= top_k, best first."""
        comps, _ = self._ranked(embedding, int(top_k))
        return self._locate(comps)

    def candidates(self, embedding: np.ndarray, n: int = 5, spacing_m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Navigation's candidate list: up to ``n`` locations [n', 3] f32 with ground-plane positions at least
        ``spacing_m`` apart and their scores [n'] f32, best first. First the mode's components in its own
        ranking (all of them for labels / threshold, so further than the top-k), each kept when it lies at
        least ``spacing_m`` from the ones kept; then, while fewer than ``n``, greedy peaks of the map the mode
        ranks on (:meth:`_ranked`) with the same spacing, among the observed cells at least ``spacing_m``
        from every kept location and scoring no higher than the last one kept (the list continues the
        ranking downwards). n' < n only when the map holds fewer such places."""
        from pipeline.memory.ranking import spaced_top_k

        n = int(n)
        pool = n if self.cfg.mode == "contrast" else sys.maxsize
        comps, rank_map = self._ranked(embedding, pool)
        xyz, scores = self._locate(comps)
        ok = np.isfinite(xyz[:, [0, 2]]).all(1)
        pick = spaced_top_k(np.nonzero(ok)[0], xyz, n, float(spacing_m))
        xyz, scores = xyz[pick], scores[pick]
        if len(xyz) < n:
            m = np.array(rank_map, dtype=np.float64, copy=True)
            if len(xyz):
                iz, ix = np.nonzero(np.isfinite(m))
                wx, wz = cell_to_world(np.stack([iz, ix], 1).astype(np.float64), self.origin_xz, self.cell_m).T
                d2 = (wx[:, None] - xyz[None, :, 0]) ** 2 + (wz[:, None] - xyz[None, :, 2]) ** 2     # [C, k]
                drop = (d2 < float(spacing_m) ** 2).any(1) | (m[iz, ix] > float(scores.min()))
                m[iz[drop], ix[drop]] = np.nan
            peaks = pick_peaks(m, float(spacing_m) / self.cell_m, n - len(xyz))
            extra = [{"cells": (np.array([iz]), np.array([ix])), "peak": float(m[iz, ix]), "centre_izx": (iz, ix)}
                     for iz, ix in peaks]
            ex, es = self._locate(extra)
            xyz, scores = np.concatenate([xyz, ex]), np.concatenate([scores, es])
        return xyz.astype(np.float32), scores.astype(np.float32)
