"""Reading the explore and perceive artifacts into :class:`FrameObs`, and grid <-> arrays.

Takes any objects with the ``Artifact`` read API (``.zarr(name)``, ``.arrow(name)``,
``.attrs``); does not import the runner.
"""

from __future__ import annotations

from typing import Iterator

import numpy as np
import pyarrow as pa

from pipeline.baselines.vlmaps.build import FrameObs, VLMapGrid
from pipeline.errors import UserError


def fixed_list_to_numpy(col: pa.ChunkedArray | pa.Array, width: int | None = None, dtype=np.float32) -> np.ndarray:
    """A ``fixed_size_list<T, n>`` column -> [N, n] array."""
    if isinstance(col, pa.ChunkedArray):
        col = col.combine_chunks()
    n = width if width is not None else col.type.list_size
    return np.asarray(col.flatten().to_numpy(zero_copy_only=False), dtype=dtype).reshape(len(col), n)


def trajectory_c2w(explore) -> np.ndarray:
    """[F, 4, 4] float64 OpenCV RDF camera-to-world of every explore frame (indexed by ``frame``)."""
    tbl = explore.arrow("trajectory")
    frames = tbl.column("frame").to_numpy()
    c2w = fixed_list_to_numpy(tbl.column("c2w"), 16, np.float64).reshape(-1, 4, 4)
    out = np.full((int(frames.max()) + 1, 4, 4), np.nan)
    out[frames] = c2w
    return out


def mask_features(perceive) -> tuple[dict[int, np.ndarray], int]:
    """Per explore frame, the [M, D] feature table indexed by mask_id (NaN rows for missing ids); and D."""
    tbl = perceive.arrow("masks")
    if tbl.num_rows == 0:
        return {}, int(perceive.attrs.get("dim", 0))
    feat = fixed_list_to_numpy(tbl.column("feature"))                  # [R, D]
    frame = tbl.column("frame").to_numpy().astype(np.int64)
    mid = tbl.column("mask_id").to_numpy().astype(np.int64)
    dim = feat.shape[1]
    out: dict[int, np.ndarray] = {}
    order = np.argsort(frame, kind="stable")
    bounds = np.flatnonzero(np.diff(frame[order])) + 1
    for grp in np.split(order, bounds):
        f = int(frame[grp[0]])
        table = np.full((int(mid[grp].max()) + 1, dim), np.nan, dtype=np.float32)
        table[mid[grp]] = feat[grp]
        out[f] = table
    return out, dim


def iter_frames(explore, perceive, frame_stride: int = 1) -> tuple[Iterator[FrameObs], int, int]:
    """(generator of FrameObs over every ``frame_stride``-th perceived frame, number of frames, feature dim)."""
    frames_z = explore.zarr("frames")
    masks_z = perceive.zarr("masks")
    perceived = np.asarray(masks_z["frames"][:]).astype(np.int64)    # [F']
    c2w = trajectory_c2w(explore)
    feats, dim = mask_features(perceive)
    if dim <= 0:
        raise UserError("perceive artifact has no mask features (masks.parquet empty and no 'dim' attr); rerun perceive")
    rows = np.arange(0, len(perceived), max(int(frame_stride), 1))
    empty = np.zeros((0, dim), dtype=np.float32)

    def gen() -> Iterator[FrameObs]:
        for r in rows:
            f = int(perceived[r])
            if f >= len(c2w) or not np.isfinite(c2w[f]).all():
                raise UserError(f"perceive frame {f} has no pose in explore trajectory.parquet; rerun perceive on this explore artifact")
            yield FrameObs(
                depth=np.asarray(frames_z["depth"][f], dtype=np.float32),
                rgb=np.asarray(frames_z["rgb"][f]),
                labels=np.asarray(masks_z["labels"][r]),
                features=feats.get(f, empty),
                c2w=c2w[f],
            )

    return gen(), len(rows), dim


def grid_to_arrays(grid: VLMapGrid) -> dict[str, np.ndarray]:
    """The ``grid.zarr`` arrays of the architecture schema."""
    return {
        "feature": grid.feature.astype(np.float16),
        "weight": grid.weight.astype(np.float32),
        "rgb": grid.rgb.astype(np.uint8),
        "obstacle": grid.obstacle.astype(bool),
        "height": grid.height.astype(np.float32),
    }
