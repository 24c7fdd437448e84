"""Simulated VLM sensor: the model in pipeline/perception/sim_vlm.py, checked term by term."""

import numpy as np
import pytest

from pipeline.errors import UserError
from pipeline.perception import build_encoder
from pipeline.perception.config import PerceptionConfig, SimVLMConfig
from pipeline.perception.sim_vlm import SimVLMEncoder
from tests.perception import synth

QUIET = dict(instance_jitter=0.0, base_noise=0.0, small_noise=0.0, far_noise=0.0, trunc_noise=0.0,
             confusion_prob=0.0)


def enc(**kw):
    return SimVLMEncoder(SimVLMConfig(**{**QUIET, **kw}), instances=synth.instances(), seed=0)


def test_noise_free_mask_is_instance_text_embedding():
    e = enc()
    rgb, d, inst = synth.frame()
    f = e.encode_masks(rgb, inst.astype(np.int16), inst, d)          # masks = instances, label k = id k
    t = e.encode_text(["white painted wall", "wooden floor", "blue leather sofa", "red wooden chair",
                       "yellow metal lamp", "green plastic chair"])
    np.testing.assert_allclose(f, t, atol=1e-5)
    assert f.dtype == np.float32 and f.shape == (6, 384)


def test_mixed_mask_is_pixel_weighted_mix():
    e = enc()
    rgb, d, inst = synth.frame()
    lab = np.full(inst.shape, -1, np.int16)
    sofa = np.argwhere(inst == 2)[:30]
    chair = np.argwhere(inst == 3)[:10]
    lab[tuple(sofa.T)] = 0
    lab[tuple(chair.T)] = 0
    f = e.encode_masks(rgb, lab, inst, d)[0]
    emb = e.instance_embeddings()
    want = 30 * emb[2] + 10 * emb[3]
    np.testing.assert_allclose(f, want / np.linalg.norm(want), atol=1e-5)


def test_instances_of_one_category_differ_with_jitter():
    e = enc(instance_jitter=0.5)
    emb = e.instance_embeddings()
    np.testing.assert_allclose(np.linalg.norm(emb, axis=1), 1.0, atol=1e-5)
    assert emb[3] @ emb[5] < 0.95                   # two chairs
    e2 = enc(instance_jitter=0.5)
    np.testing.assert_array_equal(emb, e2.instance_embeddings())   # fixed per (seed, instance)


def test_noise_sigma_grows_with_small_far_truncated():
    e = enc(base_noise=0.1, small_noise=0.2, far_noise=0.3, trunc_noise=0.4, ref_area_frac=0.05,
            ref_depth_m=2.0, max_noise=10.0)
    s = e.noise_sigma(np.array([0.05, 0.025, 0.05, 0.05, 0.1]), np.array([1.0, 1.0, 3.0, 1.0, np.nan]),
                      np.array([0.0, 0.0, 0.0, 0.5, 0.0]))
    np.testing.assert_allclose(s, [0.1, 0.3, 0.4, 0.3, 0.1])
    assert enc(base_noise=5.0, max_noise=2.0).noise_sigma(np.array([1.0]), np.array([1.0]), np.array([0.0]))[0] == 2.0


def test_noise_changes_features_deterministically():
    e = enc(base_noise=0.5)
    rgb, d, inst = synth.frame()
    lab = inst.astype(np.int16)
    a = e.encode_masks(rgb, lab, inst, d)
    np.testing.assert_array_equal(a, e.encode_masks(rgb, lab, inst.copy(), d))
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-5)
    clean = enc().encode_masks(rgb, lab, inst, d)
    cos = (a * clean).sum(1)
    assert (cos < 0.999).all() and (cos > 0.5).all()
    assert not np.array_equal(a, SimVLMEncoder(SimVLMConfig(**{**QUIET, "base_noise": 0.5}),
                                               synth.instances(), seed=1).encode_masks(rgb, lab, inst, d))


def test_small_masks_are_noisier_on_average():
    e = enc(base_noise=0.2, small_noise=0.6, ref_area_frac=0.2)
    rgb, d, inst = synth.frame()
    clean = enc().encode_masks(rgb, inst.astype(np.int16), inst, d)
    big, small = [], []
    for k in range(20):                        # different content -> different noise draws
        lab = np.full(inst.shape, -1, np.int16)
        ys, xs = np.nonzero(inst == 2)
        lab[ys, xs] = 0
        lab[ys[:20 + k], xs[:20 + k]] = 1      # a tiny sofa mask
        f = e.encode_masks(rgb, lab, inst, d)
        big.append(f[0] @ clean[2]); small.append(f[1] @ clean[2])
    assert np.mean(small) < np.mean(big) - 0.1


def test_confusion_turns_into_a_similar_category():
    e = enc(confusion_prob=1.0, confusion_temperature=1e-3)
    rgb, d, inst = synth.frame()
    f = e.encode_masks(rgb, inst.astype(np.int16), inst, d)
    cats = e.catalogue
    T = e.encode_text(cats)
    sim = T @ T.T
    np.fill_diagonal(sim, -1)
    for k, true in enumerate(["wall", "floor", "sofa", "chair", "lamp", "chair"]):
        nearest = cats[int(np.argmax(sim[cats.index(true)]))]
        got = cats[int(np.argmax(f[k] @ T.T))]
        assert got != true and got == nearest


def test_zero_shot_is_correct_without_noise():
    e = enc()
    rgb, d, inst = synth.frame()
    f = e.encode_masks(rgb, inst.astype(np.int16), inst, d)
    T = e.encode_text(e.catalogue)
    pred = [e.catalogue[i] for i in np.argmax(f @ T.T, 1)]
    assert pred == ["wall", "floor", "sofa", "chair", "lamp", "chair"]


def test_mask_without_instances_is_pure_noise():
    e = enc(base_noise=0.3)
    rgb, d, inst = synth.frame()
    inst2 = np.full_like(inst, -1)
    f = e.encode_masks(rgb, np.zeros(inst.shape, np.int16), inst2, d)
    assert f.shape == (1, 384) and abs(np.linalg.norm(f[0]) - 1) < 1e-5
    assert np.abs(f @ e.instance_embeddings().T).max() < 0.4


def test_image_goal_sees_the_centre_object():
    e = enc()
    rgb, d, inst = synth.frame(boxes=[(3, 15, 45, 25, 55, 1.5)])         # a chair in the middle
    g = e.encode_image(rgb, inst, d)
    assert g.shape == (384,)
    T = e.encode_text(e.catalogue)
    assert e.catalogue[int(np.argmax(T @ g))] == "chair"


def test_errors_are_user_errors():
    rgb, d, inst = synth.frame()
    bare = SimVLMEncoder(SimVLMConfig(), instances=None)
    assert bare.encode_text(["chair"]).shape == (1, 384)              # text works without instances
    with pytest.raises(UserError, match="instances table"):
        bare.encode_masks(rgb, inst.astype(np.int16), inst, d)
    e = enc()
    with pytest.raises(UserError, match="instance buffer"):
        e.encode_masks(rgb, inst.astype(np.int16), None, d)
    bad = inst.copy(); bad[0, 0] = 999
    with pytest.raises(UserError, match="999"):
        e.encode_masks(rgb, inst.astype(np.int16), bad, d)
    with pytest.raises(UserError, match="list of strings"):
        e.encode_text("chair")


def test_build_encoder_from_config_and_dict():
    a = build_encoder(PerceptionConfig(encoder="sim_vlm"), synth.instances())
    b = build_encoder({"encoder": "sim_vlm", "sim_vlm": {"base_noise": 0.55}}, synth.instances())
    assert a.name == b.name == "sim_vlm" and a.dim == b.dim == 384
    with pytest.raises(UserError, match="unknown"):
        build_encoder({"encoder": "nope"})
    with pytest.raises(UserError, match="bad perception config"):
        build_encoder({"no_such_key": 1})


def test_one_category_scene_cannot_be_confused():
    inst_t = synth.instances().iloc[[3]]                           # just a chair
    e = SimVLMEncoder(SimVLMConfig(**{**QUIET, "confusion_prob": 1.0}), instances=inst_t)
    rgb, d, inst = synth.frame()
    inst = np.where(inst == 3, 3, -1)
    f = e.encode_masks(rgb, np.where(inst == 3, 0, -1).astype(np.int16), inst, d)
    np.testing.assert_allclose(f[0], e.instance_embeddings()[0], atol=1e-5)
