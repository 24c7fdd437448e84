"""tinyvlm: the shipped weights match their model card; crops, geometry and losses on hand-made cases.

The whole-pipeline proof that nothing reads the instance buffer (garbage in, identical bytes out) is
``tests/test_end_to_end.py::test_no_ground_truth_between_explore_and_score``."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf

from pipeline.config import resolve_path
from pipeline.perception import build_encoder
from pipeline.perception.clip import masked_crop
from pipeline.perception.config import TinyVLMConfig, TinyVLMTrainConfig
from pipeline.perception.tinyvlm import file_sha256, geometry_features, load_tower, prepare_image, prepare_masks
from pipeline.perception.train_tinyvlm import batches, caption, check_figures, load_config, main, supcon
from pipeline.world.splits import SPLITS
from tests.perception import synth

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def card():
    return json.loads(resolve_path(TinyVLMConfig().weights).with_suffix(".json").read_text())


def test_shipped_weights_match_the_card_and_config(card):
    path = resolve_path(TinyVLMConfig().weights)
    sha = file_sha256(path)
    assert sha == card["sha256"] == TinyVLMConfig().weights_sha256
    assert sha in (ROOT / "docs/perception.md").read_text()          # the model card names the file's hash
    assert path.stat().st_size <= 10 * 2 ** 20
    lo, hi = card["train_seeds"]
    assert lo in SPLITS["train"] and hi in SPLITS["train"] and card["check_seed"] in SPLITS["train"]
    assert not lo <= card["check_seed"] <= hi                         # the check house was never trained on


def test_shipped_weights_reproduce_the_card_figures(card):
    model, _ = load_tower(resolve_path(TinyVLMConfig().weights), TinyVLMConfig().weights_sha256)
    tc = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TinyVLMTrainConfig), card["config"]))
    fig = check_figures(model, tc)
    assert fig["check_masks"] == card["check_masks"]
    assert abs(fig["check_top1"] - card["check_top1"]) <= 0.02
    assert fig["check_feature_sum"] == pytest.approx(card["check_feature_sum"], rel=2e-3)
    assert fig["check_top1"] > 10 / 60                                 # far above chance (1 / 60)


def test_crops_are_the_open_clip_masked_crop_plus_the_mask():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)
    lab = np.full((60, 80), -1, np.int16)
    lab[10:30, 20:50] = 0
    lab[40:55, 5:12] = 1
    crops, geom = prepare_masks(rgb, lab, None, 32, 0.1)
    np.testing.assert_array_equal(crops[0, :, :, :3], masked_crop(rgb, lab == 0, np.array([20, 10, 50, 30]), 32, 0.1))
    assert crops[1, 16, 16, 3] == 255 and crops[1, 0, 0, 3] == 0      # mask channel: inside / padding
    np.testing.assert_allclose(geom[0, :5], [35 / 80 - 0.5, 20 / 60 - 0.5, np.log(30 / 80), np.log(20 / 60), 1.0],
                               rtol=1e-5)
    assert (geom[:, 5:] == 0).all()                                   # no depth: depth numbers and flag are 0
    c, g = prepare_image(rgb, None, 32)
    np.testing.assert_array_equal(c[0, :, :, :3], masked_crop(rgb, np.ones((60, 80), bool), np.array([0, 0, 80, 60]), 32, 0))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 40), st.integers(0, 30), st.integers(1, 39), st.integers(1, 29), st.floats(0.6, 4.5))
def test_geometry_of_a_rectangle(x0, y0, w, h, d):
    lab = np.full((60, 80), -1, np.int16)
    lab[y0:y0 + h, x0:x0 + w] = 0
    depth = np.full((60, 80), np.float32(d))
    area = np.array([w * h], float)
    g = geometry_features(lab, depth, area, np.array([[x0, y0, x0 + w, y0 + h]]))[0]
    assert g[4] == pytest.approx(1.0) and g[6] == 1.0
    assert g[5] == pytest.approx(np.log(np.float32(d)), abs=1e-5)
    assert g[7] == pytest.approx(np.log(w / 80) + np.log(np.float32(d)), abs=1e-4)


def test_supcon_prefers_embeddings_that_group_by_instance():
    e = torch.eye(4)
    good = torch.stack([e[0], e[0], e[1], e[1]])
    bad = torch.stack([e[0], e[1], e[0], e[1]])
    gid = torch.tensor([7, 7, 9, 9])
    assert supcon(good, gid, 0.1) < 1e-3 < supcon(bad, gid, 0.1)
    assert float(supcon(good, torch.tensor([1, 2, 3, 4]), 0.1)) == 0.0   # no positives: no loss


def test_batches_take_every_instance_once_with_at_most_k_views():
    gid = np.repeat(np.arange(10), [1, 2, 3, 4, 5, 6, 7, 8, 9, 10])
    out = batches(gid, P=3, K=4, rng=np.random.default_rng(0))
    allidx = np.concatenate(out)
    assert len(np.unique(allidx)) == len(allidx)
    counts = np.bincount(gid[allidx], minlength=10)
    np.testing.assert_array_equal(counts, np.minimum(np.arange(1, 11), 4))
    assert [len(np.unique(gid[b])) for b in out] == [3, 3, 3, 1]


def test_training_and_card_houses_come_from_the_split_table():
    from pipeline.perception.sensor_card import DEFAULT_SEEDS
    from pipeline.world.splits import check_split

    tc = load_config([])
    assert tc == TinyVLMTrainConfig()                                  # the YAML repeats the dataclass defaults
    seeds = SPLITS["train"].take(tc.n_houses)
    assert seeds[0] == 100000 and all(s in SPLITS["train"] for s in seeds)
    assert tc.check_seed in SPLITS["train"] and tc.check_seed not in seeds
    check_split(DEFAULT_SEEDS, "test")
    with pytest.raises(ValueError, match="not a test seed"):
        check_split([0], "test")                                       # the card refuses a dev house


def test_caption_templates():
    f = ("chair", "red", "wooden", "kitchen")
    assert caption("a photo of a {colour} {category}", f) == "a photo of a red chair"
    assert caption("the {colour} {material} {category}", ("floor", "", "tiled", "bathroom")) == "the tiled floor"
    assert caption("a {category} in the {room}", f) == "a chair in the kitchen"


def test_tinyvlm_ignores_instance_arguments():
    enc = build_encoder({"encoder": "tinyvlm"})
    rgb, d, inst = synth.frame()
    lab = np.where(inst >= 2, inst - 2, -1).astype(np.int16)
    f = enc.encode_masks(rgb, lab, instance=inst, depth=d)
    g = enc.encode_masks(rgb, lab, instance=np.random.default_rng(0).integers(0, 9, inst.shape), depth=d)
    np.testing.assert_array_equal(f, g)
    np.testing.assert_array_equal(enc.encode_image(rgb, instance=inst, depth=d), enc.encode_image(rgb, depth=d))
    assert enc.reads_instance_buffer is False and f.shape == (4, 384)


@pytest.mark.slow
def test_retraining_a_reduced_tower_from_scratch_beats_chance(tmp_path):
    out = tmp_path / "t.pt"
    card = main(["--out", str(out), "--no-progress", "n_houses=6", "views_per_house=24", "goal_views_per_house=4",
                 "epochs=4", "width=16", "check_views=8"])
    assert out.stat().st_size < 2 ** 20 and card["n_houses"] == 6 and card["train_seeds"] == [100000, 100005]
    assert card["check_top1"] > 0.15                                  # chance: 1 / 60


@pytest.mark.slow
def test_make_train_sensor_reproduces_the_shipped_card_within_tolerance(tmp_path, card):
    """The full `make train-sensor` (about 2 min on 2 quiet cores) against the shipped card.

    Tolerance (docs/perception.md "Reproducing the weights"): check-set top-1 within 0.06 (4 of its 68
    masks) and the final caption loss within 0.05. The bytes are not expected to match (the shipped run
    predates the batch-independent MiniLM encoding, and float reductions follow the thread schedule)."""
    out = tmp_path / "t.pt"
    new = main(["--out", str(out), "--no-progress"])
    assert new["n_samples"] == card["n_samples"] and new["n_instances"] == card["n_instances"]
    assert new["steps"] == card["steps"] and new["check_masks"] == card["check_masks"]
    assert abs(new["check_top1"] - card["check_top1"]) <= 0.06
    assert abs(new["final_loss_text"] - card["final_loss_text"]) <= 0.05


def test_context_crop_of_one_pixel_grown_three_times_is_its_3x3_neighbourhood():
    from pipeline.perception.tinyvlm import context_crop

    rgb = np.arange(6 * 8 * 3, dtype=np.uint8).reshape(6, 8, 3)
    mask = np.zeros((6, 8), bool)
    mask[2, 3] = True
    # bbox of one pixel is [3, 2, 4, 3] (x0, y0, x1, y1); grown 3x about its centre (3.5, 2.5): columns 2-4, rows 1-3
    c = context_crop(rgb, mask, np.array([3, 2, 4, 3]), 3, 3.0)
    np.testing.assert_array_equal(c[:, :, :3], rgb[1:4, 2:5])            # unmasked, the neighbours included
    np.testing.assert_array_equal(c[:, :, 3], mask[1:4, 2:5] * 255)
    # at the image corner the part outside the image is black
    m2 = np.zeros((6, 8), bool)
    m2[0, 0] = True
    c2 = context_crop(rgb, m2, np.array([0, 0, 1, 1]), 3, 3.0)
    assert (c2[0] == 0).all() and (c2[:, 0] == 0).all()
    np.testing.assert_array_equal(c2[1:, 1:, :3], rgb[0:2, 0:2])


def test_context_channels_follow_the_mask_crop_and_round_trip_through_the_weights(tmp_path):
    from pipeline.perception.tinyvlm import ImageTower, TinyVLMEncoder, context_crop, save_tower

    rgb, d, inst = synth.frame()
    lab = np.where(inst >= 2, inst - 2, -1).astype(np.int16)
    plain, g0 = prepare_masks(rgb, lab, d, 16, 0.1)
    ctx, g1 = prepare_masks(rgb, lab, d, 16, 0.1, context=2.0)
    assert plain.shape[-1] == 4 and ctx.shape[-1] == 8
    np.testing.assert_array_equal(ctx[..., :4], plain)                    # the first four channels are unchanged
    np.testing.assert_array_equal(g0, g1)
    from pipeline.perception.masks import mask_stats

    _, bbox = mask_stats(lab)
    np.testing.assert_array_equal(ctx[1, :, :, 4:], context_crop(rgb, lab == 1, bbox[1], 16, 2.0))
    # the context crop shows pixels the masked crop blacks out
    assert (ctx[1, :, :, 4:7] > 0).sum() > (ctx[1, :, :, :3] > 0).sum()
    torch.manual_seed(0)
    net = ImageTower(8, 384, in_ch=8).eval()
    path = tmp_path / "ctx.pt"
    sha = save_tower(net, path, {"crop_size": 16, "crop_margin": 0.1, "context": 2.0})
    enc = TinyVLMEncoder(TinyVLMConfig(weights=str(path), weights_sha256=sha))
    assert enc.context == 2.0 and enc.model.in_ch == 8
    f = enc.encode_masks(rgb, lab, depth=d)
    assert f.shape == (4, 384) and np.allclose(np.linalg.norm(f, axis=1), 1, atol=1e-5)
    garbage = np.random.default_rng(0).integers(0, 9, inst.shape)              # the context input reads pixels only
    np.testing.assert_array_equal(enc.encode_masks(rgb, lab, instance=garbage, depth=d), f)
    assert enc.encode_image(rgb).shape == (384,)
    # a weights file without the key is a plain 4-channel tower (the previous weights, kept selectable)
    w24 = json.loads(resolve_path("pipeline/perception/weights/tinyvlm_w24.json").read_text())
    old = TinyVLMEncoder(TinyVLMConfig(weights=w24["weights"], weights_sha256=w24["sha256"]))
    assert old.context == 0.0 and old.model.in_ch == 4


def test_segmenter_masks_take_their_majority_instance_or_are_dropped():
    from pipeline.perception.train_tinyvlm import segment_masks

    inst = np.full((10, 10), -1, np.int32)
    inst[:, :5], inst[:, 5:] = 7, 9
    seg = np.full((10, 10), -1, np.int16)
    seg[:, :4] = 0            # 40 px, all instance 7
    seg[:, 4:8] = 1           # 40 px: 10 of 7, 30 of 9 -> 9 at purity 0.75
    seg[:3, 8:] = 2           # 6 px: too small for min_px 8

    class Seg:
        def segment_with_scores(self, rgb, depth):
            return seg, None

    lab, ids = segment_masks(None, None, inst, Seg(), min_px=8, purity=0.7)
    assert ids.tolist() == [7, 9]
    assert (lab == 0).sum() == 40 and (lab == 1).sum() == 40 and (lab[:3, 8:] == -1).all()
    _, ids = segment_masks(None, None, inst, Seg(), min_px=8, purity=0.8)  # 0.75 pure: dropped now
    assert ids.tolist() == [7]


def test_strong_augmentation_keeps_shapes_and_moves_the_mask_by_a_pixel():
    from dataclasses import replace

    from pipeline.perception.train_tinyvlm import augment

    x = torch.zeros(64, 8, 12, 12)
    x[:, :3, 3:9, 3:9], x[:, 3, 3:9, 3:9] = 0.5, 1.0
    g = torch.zeros(64, 9)
    tc = TinyVLMTrainConfig()
    a0, _ = augment(x, g, torch.Generator().manual_seed(0), tc)
    assert ((a0[:, 3] > 0.5).sum((1, 2)) == 36).all()                     # basic: the mask only flips
    tc = replace(tc, augment="strong", scale_jitter=0.0, colour_jitter=0.0, mask_morph=0.5)
    a, _ = augment(x, g, torch.Generator().manual_seed(0), tc)
    assert a.shape == x.shape
    area = (a[:, 3] > 0.5).sum((1, 2))
    assert set(area.tolist()) <= {16, 36, 64} and {16, 64} <= set(area.tolist())   # eroded 4x4, dilated 8x8
    eroded = area == 16
    assert ((a[eroded, :3].amax(1) > 0) == (a[eroded, 3] > 0.5)).all()       # erosion also blacks the RGB it drops
    tc = replace(tc, mask_morph=0.0, scale_jitter=0.3)
    z, _ = augment(x, g, torch.Generator().manual_seed(1), tc)
    assert ((z[:, 3] > 0.5).sum((1, 2)) >= 36).all() and ((z[:, 3] > 0.5).sum((1, 2)) > 36).any()   # zoom in only


def test_training_options_are_checked():
    from pipeline.errors import UserError

    for bad in ("schedule=linear", "augment=heavy", "mask_source=sam"):
        with pytest.raises(UserError, match=bad.split("=")[0]):
            load_config([bad])


def test_early_stop_keeps_the_best_check_epoch_and_stops_after_the_patience():
    from pipeline.perception.train_tinyvlm import _top1, build_dataset, check_set, train
    from pipeline.perception.text import MiniLMTextEncoder
    from pipeline.perception.tinyvlm import catalogue

    tc = load_config(["n_houses=1", "views_per_house=4", "goal_views_per_house=1", "epochs=5", "width=8",
                      "early_stop=1", "schedule=cosine", "check_views=2", "batch_instances=16"])
    data = build_dataset(SPLITS["train"].take(1), tc, 4, 1, progress=False)
    model, info = train(data, tc, progress=False)
    h = info["check_history"]
    assert len(h) == info["epochs_run"] <= 5
    best = int(np.argmax(h))                      # first best (a tie does not reset the patience)
    assert info["best_epoch"] == best + 1
    assert info["epochs_run"] == min(5, best + 2)  # patience 1: one epoch without a new best, then stop
    got = _top1(model, check_set(tc), MiniLMTextEncoder().encode_text(catalogue()))
    assert got == pytest.approx(h[best], abs=1e-4)  # the returned weights are the best epoch's
