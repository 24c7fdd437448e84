"""Score-free codebook sizing (memory.codebook.sizing=auto) on hand-made scenes."""

import pytest
import torch

from pipeline.camera import Intrinsics
from pipeline.errors import UserError
from pipeline.memory.codebook import auto_size, codebook_size, covered_area_m2
from pipeline.memory.config import CodebookConfig, MemoryConfig
from pipeline.memory.data import View
from pipeline.memory.build import validate_config


def views(mask_counts):
    intr = Intrinsics(width=4, height=3, fx=2.0, fy=2.0, cx=2.0, cy=1.5)
    return [View(i, torch.eye(4), intr, torch.full((3, 4), -1), torch.arange(m)) for i, m in enumerate(mask_counts)]


def floor(w_m, d_m, step=0.1):
    """Gaussian means on a w x d m floor every ``step`` m, at two heights (height must not matter)."""
    x, z = torch.meshgrid(torch.arange(0, w_m, step) + step / 2, torch.arange(0, d_m, step) + step / 2, indexing="ij")
    x, z = x.flatten(), z.flatten()
    return torch.cat([torch.stack([x, torch.zeros_like(x), z], 1), torch.stack([x, torch.full_like(x, 2.0), z], 1)])


def test_covered_area_counts_ground_cells():
    assert covered_area_m2(floor(4.0, 3.0), 0.5) == pytest.approx(12.0)
    assert covered_area_m2(torch.tensor([[0.1, 0, 0.1], [0.2, 5, 0.2], [0.7, 0, 0.1]]), 0.5) == pytest.approx(0.5)
    assert covered_area_m2(torch.zeros(0, 3), 0.5) == 0.0


def test_auto_size_by_hand():
    cfg = CodebookConfig(sizing="auto")                   # 2 m^2 per coarse cell, 1 fine entry per mask
    # 10 x 20 m = 200 m^2 -> 100 coarse cells; views with 8, 10, 12 masks -> 10 fine entries
    assert auto_size(floor(10.0, 20.0, 0.25), views([8, 10, 12]), cfg) == (100, 10)
    # clipped to the ranges: a 2 m^2 room with 40 masks per view -> (16, 16)
    assert auto_size(floor(1.0, 2.0), views([40]), cfg) == (16, 16)
    cfg.area_per_coarse_m2, cfg.fine_per_mask = 4.0, 0.5
    assert auto_size(floor(10.0, 20.0, 0.25), views([8, 10, 12]), cfg) == (50, 5)


def test_fixed_sizing_ignores_the_scene_and_bad_names_fail():
    cfg = CodebookConfig(sizing="fixed")
    assert codebook_size(floor(10, 20, 0.5), views([3]), cfg) == (96, 10)
    cfg.sizing = "guess"
    with pytest.raises(UserError, match="sizing"):
        codebook_size(floor(1, 1), views([3]), cfg)
    m = MemoryConfig()
    m.codebook.sizing = "guess"
    with pytest.raises(UserError, match="sizing"):
        validate_config(m)
    m.codebook.sizing, m.codebook.k1_range = "auto", [64, 32]
    with pytest.raises(UserError, match="k1_range"):
        validate_config(m)


def test_auto_sizing_reaches_the_built_memory(two_blobs):
    from pipeline.memory.build import build_memory
    from tests.memory.conftest import small_config

    inputs, _, _ = two_blobs
    cfg = small_config(**{"codebook.sizing": "auto", "codebook.area_per_coarse_m2": 0.01,
                          "codebook.k1_range": [3, 3], "codebook.k2_range": [2, 2], "features.iters": 20})
    out = build_memory(inputs, cfg)
    counts = out.attrs["counts"]
    assert (counts["k1"], counts["k2"], counts["entries"]) == (3, 2, 6)
    assert out.features["entry"].max() < 6 and out.features["coarse"].max() < 3
