"""Label-map utilities shared by the segmenters, the encoders and the stage.

A *label map* is an int16 image [H, W] whose value is the mask index 0..M-1 of
each pixel, or -1 where no mask covers it. Masks are numbered by decreasing
area after :func:`relabel`.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pyarrow as pa

from pipeline.errors import UserError

NONE = -1


def frame_rng(seed: int, *arrays: np.ndarray | None, salt: int = 0) -> np.random.Generator:
    """A generator seeded by ``seed``, ``salt`` and the bytes of ``arrays``.

    Seeding from the frame content makes every per-frame random choice
    deterministic and independent of which other frames are processed
    (e.g. of ``frame_stride``).
    """
    h = hashlib.blake2b(digest_size=8)
    for a in arrays:
        if a is not None:
            a = np.ascontiguousarray(a)
            h.update(str(a.shape).encode())
            h.update(a.view(np.uint8).reshape(-1).data if a.size else b"")
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, int(salt) & 0xFFFFFFFF,
                                  int.from_bytes(h.digest(), "little")])


def relabel(labels: np.ndarray, min_area: int = 1, max_masks: int | None = None,
            scores: dict[int, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Renumber an integer map into masks 0..M-1 by decreasing area (ties: smaller old id first).

    ``labels`` [H, W] any integer dtype, negative = none. Masks smaller than
    ``min_area`` pixels, and beyond the ``max_masks`` largest, become -1.
    Returns (label map [H, W] int16, scores [M] float32 taken from ``scores``
    by old id, 1.0 when absent).
    """
    labels = np.asarray(labels)
    flat = labels.reshape(-1).astype(np.int64)
    valid = flat >= 0
    if not valid.any():
        return np.full(labels.shape, NONE, np.int16), np.zeros(0, np.float32)
    ids, inv, counts = np.unique(flat[valid], return_inverse=True, return_counts=True)
    order = np.lexsort((ids, -counts))                     # by area desc, then id
    keep = order[counts[order] >= max(1, int(min_area))]
    if max_masks is not None:
        keep = keep[: int(max_masks)]
    if len(keep) > np.iinfo(np.int16).max:
        raise UserError(f"{len(keep)} masks in one frame exceed int16 label maps; lower perception.max_masks_per_frame")
    new_of_old = np.full(len(ids), NONE, np.int64)
    new_of_old[keep] = np.arange(len(keep))
    out = np.full(flat.shape, NONE, np.int16)
    out[valid] = new_of_old[inv]
    sc = np.array([1.0 if scores is None else float(scores.get(int(ids[k]), 1.0)) for k in keep], np.float32)
    return out.reshape(labels.shape), sc


def mask_stats(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-mask area [M] int32 and bbox [M, 4] int32 (x0, y0, x1, y1; x1/y1 exclusive) of a label map.

    M = labels.max() + 1; a label with no pixels gets area 0 and bbox (0, 0, 0, 0).
    """
    labels = np.asarray(labels)
    m = int(labels.max()) + 1 if labels.size else 0
    if m <= 0:
        return np.zeros(0, np.int32), np.zeros((0, 4), np.int32)
    ys, xs = np.nonzero(labels >= 0)
    lab = labels[ys, xs].astype(np.int64)
    area = np.bincount(lab, minlength=m).astype(np.int32)
    big = np.iinfo(np.int64).max
    x0 = np.full(m, big); y0 = np.full(m, big)
    x1 = np.full(m, -1); y1 = np.full(m, -1)
    np.minimum.at(x0, lab, xs); np.minimum.at(y0, lab, ys)
    np.maximum.at(x1, lab, xs); np.maximum.at(y1, lab, ys)
    bbox = np.stack([x0, y0, x1 + 1, y1 + 1], axis=1)
    bbox[area == 0] = 0
    return area, bbox.astype(np.int32)


def pixel_features(labels: np.ndarray, features: np.ndarray) -> np.ndarray:
    """Per-pixel features [H, W, D] from a label map [H, W] and mask features [M, D]; zeros where -1.

    Keeps the dtype of ``features``. Use it on one frame at a time instead of
    storing D x H x W arrays.
    """
    labels = np.asarray(labels)
    features = np.asarray(features)
    if features.ndim != 2:
        raise UserError(f"pixel_features: features must be [M, D], got shape {features.shape}")
    m = features.shape[0]
    if labels.size and int(labels.max()) >= m:
        raise UserError(f"pixel_features: label {int(labels.max())} but only {m} feature rows")
    table = np.concatenate([features, np.zeros((1, features.shape[1]), features.dtype)], axis=0)
    idx = np.where(labels >= 0, labels, m).astype(np.int64)
    return table[idx]


def border_fraction(labels: np.ndarray, m: int) -> np.ndarray:
    """Truncation per mask [m] in 0..1: pixels on the image border / (4 sqrt(area)), clipped.

    A square mask touching one side of the image scores 0.25, two sides 0.5.
    """
    labels = np.asarray(labels)
    area = np.bincount(labels[labels >= 0].astype(np.int64), minlength=m)[:m].astype(np.float64)
    ring = np.concatenate([labels[0], labels[-1], labels[1:-1, 0], labels[1:-1, -1]])
    ring = ring[ring >= 0].astype(np.int64)
    b = np.bincount(ring, minlength=m)[:m].astype(np.float64)
    return np.clip(b / np.maximum(4.0 * np.sqrt(np.maximum(area, 1.0)), 1.0), 0.0, 1.0)


def mean_depth(labels: np.ndarray, depth: np.ndarray | None, m: int) -> np.ndarray:
    """Mean valid depth (metres) per mask [m]; NaN where the mask has no valid depth (or no depth given)."""
    if depth is None:
        return np.full(m, np.nan)
    d = np.asarray(depth, np.float64)
    ok = (labels >= 0) & np.isfinite(d) & (d > 0)
    lab = labels[ok].astype(np.int64)
    s = np.bincount(lab, weights=d[ok], minlength=m)[:m]
    n = np.bincount(lab, minlength=m)[:m]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, s / np.maximum(n, 1), np.nan)


def touching_pairs(labels: np.ndarray) -> np.ndarray:
    """Unique unordered pairs [P, 2] (a < b) of labels that are 4-neighbours somewhere; -1 ignored."""
    a = np.concatenate([labels[:, :-1].reshape(-1), labels[:-1, :].reshape(-1)]).astype(np.int64)
    b = np.concatenate([labels[:, 1:].reshape(-1), labels[1:, :].reshape(-1)]).astype(np.int64)
    ok = (a != b) & (a >= 0) & (b >= 0)
    if not ok.any():
        return np.zeros((0, 2), np.int64)
    p = np.stack([np.minimum(a[ok], b[ok]), np.maximum(a[ok], b[ok])], axis=1)
    return np.unique(p, axis=0)


def erode(labels: np.ndarray, px: int) -> np.ndarray:
    """Remove ``px`` rings of boundary pixels from every mask (a pixel is boundary when a 4-neighbour differs)."""
    out = np.array(labels, copy=True)
    for _ in range(int(px)):
        pad = np.pad(out, 1, mode="edge")
        c = pad[1:-1, 1:-1]
        same = (pad[:-2, 1:-1] == c) & (pad[2:, 1:-1] == c) & (pad[1:-1, :-2] == c) & (pad[1:-1, 2:] == c)
        out = np.where(same, out, NONE).astype(labels.dtype)
    return out


def masks_table(frames: list[int], labels: list[np.ndarray], scores: list[np.ndarray],
                features: list[np.ndarray], dim: int) -> pa.Table:
    """The ``masks.parquet`` table: frame i32, mask_id i16, area i32, bbox fixed_size_list<i32,4>,
    score f32, feature fixed_size_list<f16, dim>; one row per mask of every frame."""
    fr, mid, ar, bb, sc, ft = [], [], [], [], [], []
    for f, lab, s, x in zip(frames, labels, scores, features):
        area, bbox = mask_stats(lab)
        m = len(area)
        if x.shape != (m, dim) or len(s) != m:
            raise ValueError(f"frame {f}: {m} masks but features {x.shape} and scores {len(s)}")
        fr.append(np.full(m, f, np.int32)); mid.append(np.arange(m, dtype=np.int16))
        ar.append(area); bb.append(bbox); sc.append(np.asarray(s, np.float32)); ft.append(np.asarray(x, np.float16))
    cat = (lambda xs, dt, shape: np.concatenate(xs) if xs else np.zeros(shape, dt))
    bbox = cat(bb, np.int32, (0, 4)).astype(np.int32)
    feat = cat(ft, np.float16, (0, dim)).astype(np.float16)
    return pa.table({
        "frame": pa.array(cat(fr, np.int32, (0,)), pa.int32()),
        "mask_id": pa.array(cat(mid, np.int16, (0,)), pa.int16()),
        "area": pa.array(cat(ar, np.int32, (0,)), pa.int32()),
        "bbox": pa.FixedSizeListArray.from_arrays(pa.array(bbox.reshape(-1), pa.int32()), 4),
        "score": pa.array(cat(sc, np.float32, (0,)), pa.float32()),
        "feature": pa.FixedSizeListArray.from_arrays(pa.array(feat.reshape(-1), pa.float16()), dim),
    })


def table_features(table) -> np.ndarray:
    """Features [N, D] float32 from a masks table (pyarrow Table or pandas DataFrame)."""
    if isinstance(table, pa.Table):
        col = table.column("feature").combine_chunks()
        d = col.type.list_size
        return np.asarray(col.values.to_numpy(zero_copy_only=False), np.float32).reshape(-1, d)
    vals = list(table["feature"])
    if not vals:
        return np.zeros((0, 0), np.float32)
    return np.stack([np.asarray(v, np.float32) for v in vals])
