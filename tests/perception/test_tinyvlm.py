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
