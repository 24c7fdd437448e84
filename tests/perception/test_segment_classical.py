"""Classical RGB-D graph segmentation on hand-made frames with known instances."""

import numpy as np
import pytest

from pipeline.errors import UserError
from pipeline.perception.config import ClassicalSegmenterConfig
from pipeline.perception.segment_classical import ClassicalSegmenter, depth_jumps, depth_normals
from tests.perception import synth


def best_iou(lab, target):
    ious = [((lab == m) & target).sum() / ((lab == m) | target).sum() for m in range(lab.max() + 1)]
    return max(ious) if ious else 0.0


def test_recovers_every_instance():
    rgb, d, inst = synth.frame(120, 160)
    lab, sc = ClassicalSegmenter(ClassicalSegmenterConfig()).segment_with_scores(rgb, d)
    assert lab.dtype == np.int16 and len(sc) == lab.max() + 1
    for iid in np.unique(inst):
        assert best_iou(lab, inst == iid) > 0.9, iid
    assert ((sc >= 0) & (sc <= 1)).all()


def test_depth_separates_same_colour_objects():
    # two boxes of the wall's colour: only depth and normals can find them
    rgb, d, inst = synth.frame(120, 160)
    rgb[:] = synth.COLOURS[0]
    lab = ClassicalSegmenter(ClassicalSegmenterConfig()).segment(rgb, d)
    assert best_iou(lab, inst == 2) > 0.85            # sofa at 2 m in front of the 3 m wall
    assert best_iou(lab, inst == 1) > 0.85            # floor: a normal change at the wall
    no_depth = ClassicalSegmenter(ClassicalSegmenterConfig()).segment(rgb, None)
    assert no_depth.max() == 0                        # colour alone sees one region


def test_planar_floor_has_no_depth_jumps_but_steps_do():
    _, d, inst = synth.frame(120, 160)
    ok = d > 0
    jr, jd = depth_jumps(d.astype(np.float64), ok)
    floor_edges = (inst[1:] == 1) & (inst[:-1] == 1)
    assert jd[floor_edges].max() < 1e-6
    step = (inst[1:] == 2) != (inst[:-1] == 2)
    assert jd[step & (inst[1:] != 0) & (inst[:-1] != 0)].min() > 0.1


def test_normals_of_a_fronto_parallel_plane():
    n, ok = depth_normals(np.full((8, 10), 2.0), 10.0, 10.0, 4.5, 3.5)
    assert ok.all()
    np.testing.assert_allclose(np.abs(n[..., 2]), 1.0, atol=1e-9)


def test_ignores_instance_buffer_and_invalid_depth():
    rgb, d, inst = synth.frame(120, 160)
    s = ClassicalSegmenter(ClassicalSegmenterConfig())
    a = s.segment(rgb, d, inst)
    np.testing.assert_array_equal(a, s.segment(rgb, d, np.random.default_rng(0).integers(0, 9, inst.shape)))
    bad = np.zeros_like(d)                             # all-invalid depth: colour only, still a segmentation
    b = s.segment(rgb, bad)
    assert best_iou(b, inst == 3) > 0.9


def test_uniform_image_is_one_region_and_bad_input_errors():
    s = ClassicalSegmenter(ClassicalSegmenterConfig())
    lab = s.segment(np.full((30, 40, 3), 128, np.uint8), np.full((30, 40), 2.0))
    assert (lab == 0).all()
    with pytest.raises(UserError):
        s.segment(np.zeros((30, 40), np.uint8), None)
