"""Hand-built scenes with known answers, for tests, benchmarks and docs.

:func:`blob_scene` places ``k`` spherical blobs of Gaussians in front of a row of
cameras; every view's label map is the blobs' rendered silhouettes (each blob one
mask), and each blob's masks carry a known unit vision-language feature.
"""

from __future__ import annotations

import numpy as np
import torch

from pipeline.camera import Intrinsics, look_at
from pipeline.memory.data import GaussianScene, MemoryInputs, make_view


def blob_scene(centres=((-0.8, 0.0, 4.0), (0.8, 0.0, 4.0)), n_per_blob: int = 150, blob_radius: float = 0.35,
               gaussian_radius: float = 0.07, n_views: int = 6, width: int = 48, height: int = 36,
               hfov_deg: float = 70.0, dim: int = 16, seed: int = 0, backend: str = "dense"):
    """(MemoryInputs, blob index [N] of each Gaussian, blob features [k, dim]) of a k-blob scene.

    World frame: y up; cameras at height 0 on the x axis (x in [-1, 1], z = 0) look at (0, 0, 4).
    """
    from pipeline.splat import Camera, render

    rng = np.random.default_rng(seed)
    centres = np.asarray(centres, dtype=np.float64)
    k = len(centres)
    dirs = rng.normal(size=(k, n_per_blob, 3))
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    r = blob_radius * rng.uniform(0, 1, size=(k, n_per_blob, 1)) ** (1 / 3)
    means = (centres[:, None, :] + dirs * r).reshape(-1, 3).astype(np.float32)
    blob = np.repeat(np.arange(k), n_per_blob)
    n = len(means)
    gs = GaussianScene(torch.from_numpy(means), torch.full((n, 3), 0.5), torch.full((n,), gaussian_radius),
                       torch.full((n,), 0.9))
    feats = rng.normal(size=(k, dim))
    feats /= np.linalg.norm(feats, axis=1, keepdims=True)
    intr = Intrinsics.from_hfov(width, height, hfov_deg)
    onehot = torch.nn.functional.one_hot(torch.from_numpy(blob), k).float()
    views, rows = [], []
    target = centres.mean(0)
    for i, x in enumerate(np.linspace(-1.0, 1.0, n_views)):
        c2w = look_at(np.array([x, 0.0, 0.0]), target)
        cam = Camera.from_c2w(c2w, intr)
        with torch.no_grad():
            out = render(gs.means, gs.rgb, gs.radius, gs.opacity, cam, features=onehot, backend=backend)
        sil = out.features.numpy()                                          # [H, W, k]
        labels = np.where(sil.max(-1) > 0.5, sil.argmax(-1), -1)
        present = np.unique(labels[labels >= 0])
        ids = present.astype(np.int64)
        row_ids = np.arange(len(rows), len(rows) + len(ids))
        rows += [int(b) for b in ids]
        views.append(make_view(i, c2w, intr, labels, ids, row_ids))
    mask_features = torch.from_numpy(feats[np.asarray(rows, dtype=np.int64)].astype(np.float32))
    return MemoryInputs(gs, views, mask_features, True), blob, feats.astype(np.float32)
