"""SAM backend: the reference post-processing by hand, and the automatic generator on a tiny random model."""

from functools import partial

import numpy as np
import pytest
import torch

from pipeline.errors import UserError
from pipeline.perception import build_segmenter
from pipeline.perception.config import PerceptionConfig, SamConfig
from pipeline.perception.segment_sam import SamSegmenter, resolve_masks
from tests.perception import synth


def box(h, w, y0, y1, x0, x1):
    m = np.zeros((h, w), bool)
    m[y0:y1, x0:x1] = True
    return m


def test_resolve_masks_nms_small_and_overlaps():
    big = box(20, 20, 0, 20, 0, 20)               # background surface
    obj = box(20, 20, 5, 10, 5, 10)               # 25 px object on top
    dup = box(20, 20, 5, 10, 5, 11)               # near-duplicate of obj, lower score: NMS drops it
    tiny = box(20, 20, 15, 17, 15, 17)            # 4 px: dropped
    lab, sc = resolve_masks([big, obj, dup, tiny], np.array([0.8, 0.95, 0.9, 0.99]), min_mask_px=5, nms_iou=0.8)
    assert lab.dtype == np.int16
    assert (lab[obj] == 1).all()                   # smaller mask painted over the big one
    assert (lab[~obj] == 0).all()
    np.testing.assert_allclose(sc, [0.8, 0.95])
    # a mask hidden under smaller ones down to < min_mask_px visible pixels disappears
    ring = box(20, 20, 4, 11, 4, 11)              # 49 px, 24 left visible around obj
    lab2, sc2 = resolve_masks([ring, obj], np.array([0.9, 0.7]), min_mask_px=25, nms_iou=0.99)
    np.testing.assert_array_equal(lab2 == 0, obj)
    assert (lab2[~obj] == -1).all()
    np.testing.assert_allclose(sc2, [0.7])


def tiny_sam():
    from segment_anything.modeling import ImageEncoderViT, MaskDecoder, PromptEncoder, Sam, TwoWayTransformer

    torch.manual_seed(0)
    d = 32
    return Sam(
        image_encoder=ImageEncoderViT(img_size=64, patch_size=16, embed_dim=d, depth=1, num_heads=2, out_chans=d,
                                      norm_layer=partial(torch.nn.LayerNorm, eps=1e-6), qkv_bias=True,
                                      use_rel_pos=False, window_size=0, global_attn_indexes=()),
        prompt_encoder=PromptEncoder(embed_dim=d, image_embedding_size=(4, 4), input_image_size=(64, 64),
                                     mask_in_chans=4),
        mask_decoder=MaskDecoder(num_multimask_outputs=3, transformer=TwoWayTransformer(
            depth=1, embedding_dim=d, mlp_dim=64, num_heads=2), transformer_dim=d, iou_head_depth=2,
            iou_head_hidden_dim=d),
        pixel_mean=[123.675, 116.28, 103.53], pixel_std=[58.395, 57.12, 57.375]).eval()


def test_generator_end_to_end_with_random_tiny_model():
    cfg = SamConfig(points_per_side=4, pred_iou_thresh=-100.0, stability_score_thresh=0.0,
                    min_mask_region_area=0, min_mask_px=5)
    seg = SamSegmenter(cfg, model=tiny_sam())
    rgb, _, _ = synth.frame()
    lab, sc = seg.segment_with_scores(rgb)
    assert lab.shape == rgb.shape[:2] and lab.dtype == np.int16
    m = lab.max() + 1
    assert m >= 1 and len(sc) == m
    assert set(np.unique(lab)) <= set(range(-1, m))
    assert (np.bincount(lab[lab >= 0]) >= 5).all()
    seg2 = SamSegmenter(SamConfig(**{**cfg.__dict__, "max_side": 40}), model=seg.model)
    lab2 = seg2.segment(rgb)                       # downscaled input, labels back at full size
    assert lab2.shape == rgb.shape[:2]


def test_missing_checkpoint_fails_at_construction(tmp_path):
    with pytest.raises(UserError, match="sam_vit_h_4b8939.pth"):
        build_segmenter(PerceptionConfig(segmenter="sam"))
    with pytest.raises(UserError, match="does not exist"):
        build_segmenter(PerceptionConfig(segmenter="sam", sam=SamConfig(checkpoint=str(tmp_path / "x.pth"))))
    bad = tmp_path / "bad.pth"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(UserError, match="could not be loaded"):
        build_segmenter(PerceptionConfig(segmenter="sam", sam=SamConfig(model_type="vit_b", checkpoint=str(bad))))
