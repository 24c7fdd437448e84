"""Simulator segmenter: every error knob does what it says, and nothing else."""

import numpy as np
import pytest

from pipeline.errors import UserError
from pipeline.perception.config import SimSegmenterConfig
from pipeline.perception.segment_sim import SimSegmenter
from tests.perception import synth

CLEAN = dict(min_area_px=1, max_depth_m=100.0, drop_prob=0.0, merge_prob=0.0, split_prob=0.0, erode_px=0)


def seg(**kw):
    return SimSegmenter(SimSegmenterConfig(**{**CLEAN, **kw}), seed=0)


def same_partition(lab, inst):
    """Each mask is exactly one instance and vice versa."""
    pairs = {(int(a), int(b)) for a, b in zip(lab.ravel(), inst.ravel())}
    return len(pairs) == len({a for a, _ in pairs}) == len({b for _, b in pairs})


def test_no_errors_reproduces_instance_buffer():
    rgb, d, inst = synth.frame()
    lab, sc = seg().segment_with_scores(rgb, d, inst)
    assert lab.dtype == np.int16 and lab.shape == inst.shape
    assert same_partition(lab, inst)
    assert len(sc) == lab.max() + 1 == len(np.unique(inst))
    areas = np.bincount(lab.ravel())
    assert (np.diff(areas) <= 0).all()           # numbered by decreasing area


def test_drop_small_and_far():
    rgb, d, inst = synth.frame()
    lamp_area = int((inst == 4).sum())
    lab = seg(min_area_px=lamp_area + 1).segment(rgb, d, inst)
    assert (lab[inst == 4] == -1).all()
    lab = seg(max_depth_m=2.2).segment(rgb, d, inst)     # wall (3 m) and lamp (2.5 m) are beyond
    assert (lab[inst == 0] == -1).all() and (lab[inst == 4] == -1).all()
    assert (lab[inst == 3] >= 0).all()
    lab = seg(drop_prob=1.0).segment(rgb, d, inst)
    assert (lab == -1).all()


def test_merge_all_touching():
    rgb, d, inst = synth.frame()
    lab, sc = seg(merge_prob=1.0).segment_with_scores(rgb, d, inst)
    # every instance touches the wall or the floor, so all merge into one mask
    assert lab.max() == 0 and (lab >= 0).all()
    assert sc[0] == SimSegmenterConfig().score_merged


def test_split_large():
    rgb, d, inst = synth.frame()
    lab = seg(split_prob=1.0, split_min_frac=0.2).segment(rgb, d, inst)
    wall = lab[inst == 0]
    parts, counts = np.unique(wall, return_counts=True)
    assert len(parts) == 2 and abs(counts[0] - counts[1]) <= 0.1 * counts.sum()
    assert len(np.unique(lab[inst == 4])) == 1            # small ones untouched


def test_erode_removes_boundaries():
    rgb, d, inst = synth.frame()
    lab = seg(erode_px=1).segment(rgb, d, inst)
    for y, x in [(27, 8), (27, 35)]:                      # on the sofa's top edge (row int(.45 * 60) = 27)
        assert inst[y, x] == 2 and lab[y, x] == -1
    assert lab[40, 20] >= 0                                # sofa interior kept


def test_deterministic_and_seeded():
    rgb, d, inst = synth.frame()
    s = SimSegmenter(SimSegmenterConfig(merge_prob=0.5, split_prob=0.5, drop_prob=0.3), seed=3)
    a = s.segment(rgb, d, inst)
    np.testing.assert_array_equal(a, s.segment(rgb, d, inst.copy()))
    outs = {SimSegmenter(SimSegmenterConfig(merge_prob=0.5, split_prob=0.5, drop_prob=0.3), seed=k)
            .segment(rgb, d, inst).tobytes() for k in range(6)}
    assert len(outs) > 1


def test_needs_instance_buffer():
    rgb, d, _ = synth.frame()
    with pytest.raises(UserError, match="instance buffer"):
        seg().segment(rgb, d, None)


def test_empty_buffer_gives_no_masks():
    rgb, d, inst = synth.frame()
    lab, sc = seg().segment_with_scores(rgb, d, np.full_like(inst, -1))
    assert (lab == -1).all() and len(sc) == 0
