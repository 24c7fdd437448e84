"""The dev-house diagnosis of LagMemo's misses (pipeline/eval/diagnose.py): hand-made cases."""

from types import SimpleNamespace

import numpy as np
import pandas as pd
import torch

from pipeline.eval.diagnose import cause_of, cosine_ranks, gaussian_instances, mask_instances
from pipeline.memory.data import resample_nearest


class _Cache:
    def __init__(self, weights):
        self.weights = weights

    def get(self, view):
        return self.weights[view.frame]


def _w(pixel, gaussian, weight):
    return SimpleNamespace(pixel=torch.tensor(pixel, dtype=torch.int32), gaussian=torch.tensor(gaussian, dtype=torch.int32),
                           weight=torch.tensor(weight, dtype=torch.float32))


def test_gaussian_label_is_the_heaviest_instance_over_views():
    # 2x2 image; frame 0: pixels 0,1 instance 7, pixels 2,3 instance 9; frame 1 all instance 9
    inst = {0: np.array([[7, 7], [9, 9]]), 1: np.array([[9, 9], [9, 9]])}
    # Gaussian 0: 0.6 on instance 7 (frame 0) vs 0.5 on 9 (frame 1) -> 7; Gaussian 1: 0.3 on 7, 0.2 + 0.2 on 9 -> 9;
    # Gaussian 2 never drawn -> -1
    cache = _Cache({0: _w([0, 1, 2], [0, 1, 1], [0.6, 0.3, 0.2]), 1: _w([0, 3], [0, 1], [0.5, 0.2])})
    views = [SimpleNamespace(frame=0), SimpleNamespace(frame=1)]
    assert gaussian_instances(cache, views, inst, 3).tolist() == [7, 9, -1]


def test_mask_instance_and_purity():
    # one frame, 2x3; mask 0 covers 3 pixels (2 of instance 4, 1 of instance 5); mask 1 covers 1 pixel of 5
    labels = np.array([[[0, 0, 0], [1, -1, -1]]])
    instance = np.array([[[4, 4, 5], [5, 5, 5]]])
    masks = pd.DataFrame({"frame": [0, 0], "mask_id": [1, 0]})        # table order differs from ids
    inst, pur = mask_instances(masks, np.array([0]), labels, instance)
    assert inst.tolist() == [5, 4]
    np.testing.assert_allclose(pur, [1.0, 2 / 3])


def test_resample_nearest_keeps_identity_and_halves():
    a = np.arange(16).reshape(4, 4)
    assert resample_nearest(a, 4, 4) is a
    # dst pixel 0 sits at source 0.5 -> 0 (half to even), pixel 1 at 2.5 -> 2
    assert resample_nearest(a, 2, 2).tolist() == [[0, 2], [8, 10]]


def test_cosine_ranks():
    feats = np.array([[1.0, 0.0], [0.0, 1.0], [0.7, 0.7]])
    assert cosine_ranks(np.array([1.0, 0.1]), feats).tolist() == [1, 3, 2]


def test_cause_rules_in_order():
    base = {"n_target_masks": 3, "main_entry": 2, "main_kept": True, "oracle_rank": 1, "language_purity": 0.9,
            "purity": 0.9}
    assert cause_of(base, 5) == "other"
    assert cause_of({**base, "purity": 0.2}, 5) == "geometry"
    assert cause_of({**base, "purity": 0.2, "language_purity": 0.1}, 5) == "association"
    assert cause_of({**base, "language_purity": 0.1, "oracle_rank": 6}, 5) == "sensor"
    assert cause_of({**base, "oracle_rank": 6, "main_kept": False}, 5) == "dropped"
    assert cause_of({**base, "main_kept": False, "n_target_masks": 0}, 5) == "segmentation"
