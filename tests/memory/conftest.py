"""Shared fixtures: a hand-built two-blob scene with known per-blob features, and its memory."""

import pytest
import torch

from pipeline.memory.build import build_memory
from pipeline.memory.config import MemoryConfig
from pipeline.memory.synthetic import blob_scene


def small_config(**over) -> MemoryConfig:
    cfg = MemoryConfig()
    cfg.render_backend = "dense"
    cfg.views.min_mask_pixels = 1
    cfg.views.min_weight = 0.0
    cfg.codebook.sizing, cfg.codebook.k1, cfg.codebook.k2 = "fixed", 2, 2
    cfg.features.iters = 60
    cfg.codebook.st_iters = 10
    cfg.codebook.reassign_every = 5
    cfg.autoencoder.ae_iters = 300
    cfg.autoencoder.render_iters = 60
    for k, v in over.items():
        obj = cfg
        *path, last = k.split(".")
        for p in path:
            obj = getattr(obj, p)
        setattr(obj, last, v)
    return cfg


@pytest.fixture
def make_config():
    """small_config as a fixture: make_config(**{"features.iters": 10})."""
    return small_config


@pytest.fixture(autouse=True)
def _threads():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture(scope="session")
def two_blobs():
    """(MemoryInputs, blob [N], blob features [2, 16]); blob 0 at x = -0.8, blob 1 at x = +0.8 (z = 4)."""
    torch.set_num_threads(1)
    return blob_scene()


@pytest.fixture(scope="session")
def two_blob_memory(two_blobs):
    torch.set_num_threads(1)
    inputs, blob, feats = two_blobs
    return build_memory(inputs, small_config())
