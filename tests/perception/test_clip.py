"""open_clip backend with deliberately random weights (tests only): shapes, batching, masking, normalisation.

A small open_clip architecture (ViT-S-32) keeps this fast; the code path is the one ViT-B-16 takes.
"""

import numpy as np
import pytest
import torch

from pipeline.errors import UserError
from pipeline.perception import build_encoder
from pipeline.perception.clip import OpenClipEncoder, find_pretrained, masked_crop
from pipeline.perception.config import OpenClipConfig, PerceptionConfig
from tests.perception import synth


@pytest.fixture(scope="module")
def enc():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)          # small batches: one thread is as fast and immune to busy cores
    torch.manual_seed(0)
    yield OpenClipEncoder(OpenClipConfig(model="ViT-S-32", batch_size=2), random_weights=True)
    torch.set_num_threads(threads)


def test_masked_crop_blacks_out_and_pads_square():
    rgb = np.full((10, 20, 3), 200, np.uint8)
    mask = np.zeros((10, 20), bool)
    mask[2:6, 4:12] = True                 # 4 x 8 box
    mask[2, 4] = False
    crop = masked_crop(rgb, mask, np.array([4, 2, 12, 6]), 8, 0.0)
    assert crop.shape == (8, 8, 3)
    np.testing.assert_array_equal(crop[:2], 0)       # padding above (8 wide, 4 tall -> 2 rows each side)
    np.testing.assert_array_equal(crop[6:], 0)
    assert (crop[3:5] == 200).all() and (crop[2, 0] == 0).all()   # masked-out corner pixel is black


def test_shapes_normalisation_and_batching(enc):
    rgb, d, inst = synth.frame()
    lab = inst.astype(np.int16)
    f = enc.encode_masks(rgb, lab)
    assert f.shape == (6, enc.dim) and f.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 1.0, atol=1e-5)
    enc.cfg.batch_size = 16                            # same weights, one batch instead of three
    try:
        np.testing.assert_allclose(enc.encode_masks(rgb, lab), f, atol=1e-4)
    finally:
        enc.cfg.batch_size = 2
    t = enc.encode_text(["chair", "sofa", "chair"])
    assert t.shape == (3, enc.dim) and np.array_equal(t[0], t[2])
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-5)
    g = enc.encode_image(rgb)
    assert g.shape == (enc.dim,) and abs(np.linalg.norm(g) - 1) < 1e-5


def test_pixels_outside_the_mask_do_not_matter(enc):
    rgb, d, inst = synth.frame()
    lab = np.where(inst == 2, 0, -1).astype(np.int16)      # only the sofa
    a = enc.encode_masks(rgb, lab)
    rgb2 = rgb.copy()
    rgb2[inst != 2] = np.random.default_rng(0).integers(0, 255, ((inst != 2).sum(), 3))
    np.testing.assert_allclose(enc.encode_masks(rgb2, lab), a, atol=1e-5)
    rgb3 = rgb.copy()
    rgb3[inst == 2] = 255 - rgb3[inst == 2]
    assert np.abs(enc.encode_masks(rgb3, lab) - a).max() > 1e-3


def test_missing_weights_fail_at_construction(tmp_path):
    with pytest.raises(UserError, match="laion2b_s34b_b88k"):
        find_pretrained("ViT-B-16", "laion2b_s34b_b88k", cache_dir=str(tmp_path))
    with pytest.raises(UserError, match="no pretrained tag"):
        find_pretrained("ViT-B-16", "no_such_tag")
    with pytest.raises(UserError, match="does not exist"):
        build_encoder(PerceptionConfig(encoder="open_clip", open_clip=OpenClipConfig(checkpoint=str(tmp_path / "x.pt"))))
    with pytest.raises(UserError, match="not found locally"):
        build_encoder(PerceptionConfig(encoder="open_clip", open_clip=OpenClipConfig(cache_dir=str(tmp_path))))
