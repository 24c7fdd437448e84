"""Calibration metrics on hand-made frames: a noise-free sensor is perfect, a pure-noise one is at chance."""

import numpy as np

from pipeline.perception.calibrate import gt_masks, measure, to_markdown
from pipeline.perception.config import SimVLMConfig
from pipeline.perception.sim_vlm import SimVLMEncoder
from tests.perception import synth

QUIET = dict(instance_jitter=0.3, base_noise=0.0, small_noise=0.0, far_noise=0.0, trunc_noise=0.0,
             confusion_prob=0.0)


def views(n=4):
    out = [synth.frame(boxes=[(2, 27 + k, 48, 8 + k, 36, 2.0), (3, 30, 51, 44, 56 - k, 1.5),
                              (5, 33, 54, 60, 74, 1.2), (4, 12, 30, 40, 43 + k, 2.5)]) for k in range(n)]
    return [np.stack(x) for x in zip(*out)]


def test_gt_masks():
    inst = np.array([[3, 3, -1], [7, 3, 7]])
    lab, ids = gt_masks(inst, min_px=2)
    np.testing.assert_array_equal(ids, [3, 7])
    np.testing.assert_array_equal(lab, [[0, 0, -1], [1, 0, 1]])


def test_noise_free_sensor_is_perfect_and_noise_only_is_not():
    rgb, d, inst = views()
    r = measure(rgb, d, inst, synth.instances(), SimVLMEncoder(SimVLMConfig(**QUIET), synth.instances()),
                stride=1, min_px=5, progress=False)
    assert r["zero_shot_top1_objects"] == 1.0 and r["instance_retrieval_top1"] == 1.0
    assert r["within_category_retrieval_top1"] == 1.0 and r["within_category_chance"] == 0.5   # two chairs
    assert r["n_object_masks"] == 4 * 4 and sum(b["n"] for b in r["zero_shot_by_size"]) == 16
    noisy = SimVLMEncoder(SimVLMConfig(**{**QUIET, "base_noise": 50.0, "max_noise": 50.0}), synth.instances())
    r2 = measure(rgb, d, inst, synth.instances(), noisy, stride=1, min_px=5, progress=False)
    assert r2["zero_shot_top1_objects"] < 0.5
    assert "zero-shot category top-1" in to_markdown(r, "synthetic")
