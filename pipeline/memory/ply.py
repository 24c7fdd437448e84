"""``memory.ply``: the Gaussian centres coloured by codebook entry, for point-cloud viewers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from plyfile import PlyData, PlyElement

GREY = np.array([128, 128, 128], dtype=np.uint8)


def entry_colours(entry: np.ndarray, keep: np.ndarray | None = None, seed: int = 7) -> np.ndarray:
    """[N, 3] uint8 colour per Gaussian: a fixed random colour per entry; grey for -1 and dropped entries."""
    entry = np.asarray(entry, dtype=np.int64)
    n_e = int(entry.max(initial=-1)) + 1
    palette = np.random.default_rng(seed).integers(40, 256, size=(max(n_e, 1), 3)).astype(np.uint8)
    if keep is not None:
        palette[: len(keep)][~np.asarray(keep, bool)[:n_e]] = GREY
    out = np.tile(GREY, (len(entry), 1))
    ok = entry >= 0
    out[ok] = palette[entry[ok]]
    return out


def write_memory_ply(path: str | Path, means: np.ndarray, colours: np.ndarray, entry: np.ndarray) -> None:
    """Binary PLY with vertex x, y, z (float32, world), red, green, blue (uint8) and entry (int16)."""
    means = np.asarray(means, dtype=np.float32)
    v = np.empty(len(means), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"),
                                    ("blue", "u1"), ("entry", "i2")])
    v["x"], v["y"], v["z"] = means[:, 0], means[:, 1], means[:, 2]
    v["red"], v["green"], v["blue"] = colours[:, 0], colours[:, 1], colours[:, 2]
    v["entry"] = np.asarray(entry, dtype=np.int16)
    PlyData([PlyElement.describe(v, "vertex")], text=False).write(str(path))


def read_memory_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(means [N, 3] float32, colours [N, 3] uint8, entry [N] int16) of a ``memory.ply``."""
    v = PlyData.read(str(path))["vertex"]
    means = np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float32)
    cols = np.stack([v["red"], v["green"], v["blue"]], 1).astype(np.uint8)
    return means, cols, np.asarray(v["entry"], dtype=np.int16)
