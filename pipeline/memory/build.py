"""Build the language memory from :class:`~pipeline.memory.data.MemoryInputs` (no runner needed).

:func:`build_memory` runs the whole method for either quantizer and returns plain arrays and
tables (:class:`MemoryBuild`); :func:`write_memory` stores them through an artifact writer.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa
import torch
import torch.nn.functional as F

from pipeline.errors import UserError
from pipeline.memory.association import Association, associate
from pipeline.memory.autoencoder import learn_latents, train_autoencoder
from pipeline.memory.codebook import build_codebook
from pipeline.memory.data import MemoryInputs
from pipeline.memory.features import learn_instance_features
from pipeline.memory.kmeans import kmeans
from pipeline.memory.ply import entry_colours, write_memory_ply
from pipeline.memory.render import WeightCache

log = logging.getLogger("pipeline.memory")


@dataclass
class MemoryBuild:
    features: dict[str, np.ndarray]          # -> features.zarr
    codebook: pa.Table                       # -> codebook.parquet
    attrs: dict                              # -> manifest attrs
    summary: dict                            # -> manifest summary
    ply_colours: np.ndarray | None = None    # [N, 3] uint8 colour by entry
    extra_arrays: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # e.g. decoder.zarr
    extra_attrs: dict[str, dict] = field(default_factory=dict)                     # zarr attrs of extra_arrays
    history: dict[str, list] = field(default_factory=dict)
    association: Association | None = None   # the codebook path's 2D-3D association (not written; diagnostics)


def _plain(cfg) -> dict:
    from omegaconf import OmegaConf

    if OmegaConf.is_config(cfg):
        return OmegaConf.to_container(cfg, resolve=True)
    from dataclasses import asdict, is_dataclass

    return asdict(cfg) if is_dataclass(cfg) else dict(cfg)


def validate_config(cfg) -> None:
    """Raise :class:`UserError` on values the memory cannot work with."""
    if cfg.quantizer not in ("codebook", "autoencoder"):
        raise UserError(f"memory.quantizer must be codebook or autoencoder, got {cfg.quantizer!r}")
    if cfg.dim < 1 or cfg.codebook.k1 < 1 or cfg.codebook.k2 < 1:
        raise UserError(f"memory.dim, memory.codebook.k1 and k2 must be >= 1 (got {cfg.dim}, {cfg.codebook.k1}, {cfg.codebook.k2})")
    if cfg.codebook.k1 * cfg.codebook.k2 > 32767:
        raise UserError("memory.codebook.k1 * k2 must fit int16 (<= 32767)")
    cb = cfg.codebook
    if cb.sizing not in ("fixed", "auto"):
        raise UserError(f"memory.codebook.sizing must be fixed or auto, got {cb.sizing!r}")
    if cb.sizing == "auto" and (len(cb.k1_range) != 2 or len(cb.k2_range) != 2 or not 1 <= cb.k1_range[0] <= cb.k1_range[1]
                                or not 1 <= cb.k2_range[0] <= cb.k2_range[1] or cb.k1_range[1] * cb.k2_range[1] > 32767
                                or cb.area_per_coarse_m2 <= 0 or cb.area_cell_m <= 0):
        raise UserError("memory.codebook (sizing=auto): k1_range / k2_range must be [lo, hi] with 1 <= lo <= hi and "
                        "hi1 * hi2 <= 32767; area_per_coarse_m2 and area_cell_m must be > 0")
    if cfg.association.weighting not in ("mean", "score"):
        raise UserError(f"memory.association.weighting must be mean or score, got {cfg.association.weighting!r}")
    if cfg.association.distance not in ("l1", "l1_mean"):
        raise UserError(f"memory.association.distance must be l1 or l1_mean, got {cfg.association.distance!r}")
    if cfg.association.frame_stride < 1 or cfg.association.max_views < 0:
        raise UserError("memory.association.frame_stride must be >= 1 and max_views >= 0 (0 = all), got "
                        f"{cfg.association.frame_stride} and {cfg.association.max_views}")
    if not 0 < cfg.views.resolution_scale <= 4:
        raise UserError(f"memory.views.resolution_scale must be in (0, 4], got {cfg.views.resolution_scale}")


def _fixed_list(a: np.ndarray, typ) -> pa.FixedSizeListArray:
    a = np.ascontiguousarray(a)
    return pa.FixedSizeListArray.from_arrays(pa.array(a.reshape(-1), type=typ), a.shape[1])


def codebook_table(entry_ids, coarse, fine, language, inst, n_gauss, occupancy, keep) -> pa.Table:
    """The ``codebook.parquet`` table (one row per non-empty entry). Entry locations are not stored:
    they depend on the query rule (``localize.lagmemo``) and are computed from ``features.zarr`` at query time."""
    return pa.table({
        "entry": pa.array(np.asarray(entry_ids, np.int16)),
        "coarse": pa.array(np.asarray(coarse, np.int16)),
        "fine": pa.array(np.asarray(fine, np.int16)),
        "feature": _fixed_list(np.asarray(language, np.float16), pa.float16()),
        "inst_feature": _fixed_list(np.asarray(inst, np.float32), pa.float32()),
        "n_gaussians": pa.array(np.asarray(n_gauss, np.int32)),
        "occupancy": pa.array(np.asarray(occupancy, np.int32)),
        "keep": pa.array(np.asarray(keep, bool)),
    })


def build_memory(inputs: MemoryInputs, cfg, progress: bool = False, cache: WeightCache | None = None) -> MemoryBuild:
    """Run feature learning, codebook and association (or the autoencoder ablation) on ``inputs``."""
    validate_config(cfg)
    t0 = time.perf_counter()
    gen = torch.Generator().manual_seed(int(cfg.seed))
    gs, views = inputs.gaussians, inputs.views
    if cache is None:
        cache = WeightCache(gs, views, cfg.render_backend, cfg.views.min_weight, progress)
    timings = {"weights_s": time.perf_counter() - t0}
    log.info("memory: %d Gaussians, %d views, weight cache %.1f MB", gs.n, len(views), cache.nbytes / 2**20)
    if cfg.quantizer == "autoencoder":
        out = _build_autoencoder(inputs, cache, cfg, gen, progress, timings)
    else:
        out = _build_codebook(inputs, cache, cfg, gen, progress, timings)
    timings["total_s"] = time.perf_counter() - t0
    out.attrs.update({
        "quantizer": cfg.quantizer,
        "label": str(cfg.label),
        "keyframes": bool(inputs.keyframes),
        "dim": int(out.features["feature"].shape[1]),
        "language_dim": int(inputs.mask_features.shape[1]),
        "autoencoder": _plain(cfg.autoencoder),
        "timings": {k: round(v, 3) for k, v in timings.items()},
    })
    out.summary.update({k: round(v, 2) for k, v in timings.items()})
    return out


def _common_arrays(gs, feature: torch.Tensor, entry: torch.Tensor, coarse: torch.Tensor) -> dict[str, np.ndarray]:
    return {
        "feature": feature.numpy().astype(np.float16),                 # [N, d]
        "entry": entry.numpy().astype(np.int16),                       # [N]
        "coarse": coarse.numpy().astype(np.int16),                     # [N]
        "means": gs.means.numpy().astype(np.float32),                  # [N, 3] world (for the index and viewers)
        "opacity": gs.opacity.numpy().astype(np.float16),              # [N]
    }


def _build_codebook(inputs: MemoryInputs, cache, cfg, gen, progress, timings) -> MemoryBuild:
    gs, views = inputs.gaussians, inputs.views
    t = time.perf_counter()
    raw, hist = learn_instance_features(cache, gs.n, views, cfg.features, cfg.dim, gen, progress)
    timings["features_s"] = time.perf_counter() - t
    t = time.perf_counter()
    cb = build_codebook(cache, raw, gs.means, gs.opacity, views, cfg.codebook, cfg.features, gen, progress,
                        seen_weight=cache.seen_weight)
    timings["codebook_s"] = time.perf_counter() - t
    t = time.perf_counter()
    feat = F.normalize(cb.raw, dim=1)
    entry = cb.entry
    assoc_views = inputs.association_views
    assoc = associate(cache, entry, cb.n_entries, cb.centres, feat, assoc_views, inputs.mask_features, cfg.association,
                      cfg.features.min_silhouette, progress)
    timings["association_s"] = time.perf_counter() - t
    n_g = torch.bincount(entry[entry >= 0], minlength=cb.n_entries).numpy()
    ids = np.nonzero(n_g > 0)[0]
    keep = assoc.keep.numpy() & (n_g > 0)
    table = codebook_table(ids, ids // cb.k2, ids % cb.k2, assoc.language.numpy()[ids], cb.centres.numpy()[ids],
                           n_g[ids], assoc.occupancy.numpy()[ids], keep[ids])
    arrays = _common_arrays(gs, feat, entry, cb.coarse)
    counts = {
        "gaussians": gs.n, "views": len(views), "masks": int(inputs.mask_features.shape[0]),
        "masks_in_views": int(sum(v.n_masks for v in views)),
        "association_views": len(assoc_views),
        "masks_in_association_views": int(sum(v.n_masks for v in assoc_views)),
        "masks_matched": int(assoc.mask_matched.sum()),
        "k1": int(cb.k1), "k2": int(cb.k2),
        "entries": int(cb.n_entries), "entries_nonempty": int(len(ids)), "entries_kept": int(keep.sum()),
        "gaussians_in_kept_entries": int(n_g[keep].sum()),
    }
    summary = {"entries_kept": counts["entries_kept"], "final_cohesion": hist[-1]["cohesion"] if hist else None}
    return MemoryBuild(arrays, table, {"counts": counts}, summary, entry_colours(entry.numpy(), keep),
                       history={"features": hist}, association=assoc)


def _build_autoencoder(inputs: MemoryInputs, cache, cfg, gen, progress, timings) -> MemoryBuild:
    gs, views = inputs.gaussians, inputs.views
    acfg = cfg.autoencoder
    t = time.perf_counter()
    model = train_autoencoder(inputs.mask_features, acfg, gen, progress)
    with torch.no_grad():
        targets = model.encode(inputs.mask_features)                          # [R, L]
    timings["autoencoder_s"] = time.perf_counter() - t
    t = time.perf_counter()
    lat = learn_latents(cache, gs.n, views, targets, acfg, cfg.features, gen, progress)   # [N, L]
    timings["latents_s"] = time.perf_counter() - t
    # segments for viewing and for the codebook-shaped table: k-means over [latent, position]
    k = cfg.codebook.k1 * cfg.codebook.k2
    span = (targets.max(0).values - targets.min(0).values).clamp_min(1e-6)
    x = torch.cat([(lat - targets.min(0).values) / span, gs.means * cfg.codebook.pos_weight], 1)
    km = kmeans(x, min(k, gs.n), cfg.codebook.kmeans_iters, gen)
    entry = km.assign
    n_e = km.centres.shape[0]
    n_g = torch.bincount(entry, minlength=n_e).numpy()
    ids = np.nonzero(n_g > 0)[0]
    mean_lat = torch.zeros(n_e, lat.shape[1]).index_add_(0, entry, lat) / torch.from_numpy(n_g).clamp_min(1)[:, None]
    with torch.no_grad():
        language = model.decode(mean_lat).numpy()
    occupancy = np.zeros(n_e, dtype=np.int64)
    for v in views:
        ch = cache.label_channels(v, entry, n_e)                             # [H, W, E]
        occupancy += ((ch > cfg.association.entry_silhouette).sum((0, 1)) >= cfg.views.min_mask_pixels).numpy()
    keep = (occupancy >= cfg.association.min_occupancy) & (n_g > 0)
    table = codebook_table(ids, ids // cfg.codebook.k2, ids % cfg.codebook.k2, language[ids],
                           mean_lat.numpy()[ids],
                           n_g[ids], occupancy[ids], keep[ids])
    arrays = _common_arrays(gs, lat, entry, entry // cfg.codebook.k2)
    timings["segments_s"] = time.perf_counter() - t
    dec = model.decoder_arrays()
    counts = {"gaussians": gs.n, "views": len(views), "masks": int(inputs.mask_features.shape[0]),
              "entries": int(n_e), "entries_nonempty": int(len(ids)), "entries_kept": int(keep.sum())}
    return MemoryBuild(arrays, table, {"counts": counts}, {"entries_kept": counts["entries_kept"]},
                       entry_colours(entry.numpy(), keep), extra_arrays={"decoder": dec},
                       extra_attrs={"decoder": {"n_layers": len(dec) // 2}})


def write_memory(out, build: MemoryBuild, means: np.ndarray) -> None:
    """Write a :class:`MemoryBuild` through an :class:`~pipeline.store.ArtifactWriter`."""
    n = len(build.features["entry"])
    chunks = {k: (min(n, 1 << 18),) + tuple(v.shape[1:]) for k, v in build.features.items()}
    out.write_arrays("features", build.features, chunks=chunks)
    out.write_table("codebook", build.codebook)
    for name, arrays in build.extra_arrays.items():
        out.write_arrays(name, arrays, attrs=build.extra_attrs.get(name))
    write_memory_ply(out.file("memory.ply"), means, build.ply_colours, build.features["entry"])
    out.attrs.update(build.attrs)
