"""The perceive loop: bad input is a clear error or a counted skip, never a crash deep inside a model."""

import numpy as np
import pytest

from pipeline.errors import UserError
from pipeline.perception.config import SimSegmenterConfig
from pipeline.perception.run import perceive
from pipeline.perception.segment_sim import SimSegmenter
from tests.perception import synth


class MeanColourEncoder:
    """A transparent stand-in encoder: feature = normalised mean colour + 1 of the mask (D = 4)."""

    name = "mean_colour"
    dim = 4

    def __init__(self):
        self.calls = []

    def encode_masks(self, rgb, labels, instance=None, depth=None):
        self.calls.append(depth is None)
        m = labels.max() + 1
        out = np.stack([np.r_[rgb[labels == k].mean(0), 1.0] for k in range(m)])
        return (out / np.linalg.norm(out, axis=1, keepdims=True)).astype(np.float32)


def frames(n=4):
    rgb, d, inst = zip(*[synth.frame() for _ in range(n)])
    return np.stack(rgb), np.stack(d), np.stack(inst)


SEG = SimSegmenter(SimSegmenterConfig(drop_prob=0.0, merge_prob=0.0, split_prob=0.0, erode_px=0, min_area_px=1))


def test_outputs_and_table_agree():
    rgb, d, inst = frames(5)
    r = perceive(rgb, d, inst, SEG, MeanColourEncoder(), frame_stride=2, progress=False)
    np.testing.assert_array_equal(r.frames, [0, 2, 4])
    assert r.labels.shape == (3, 60, 80) and r.labels.dtype == np.int16
    t = r.table.to_pandas()
    assert len(t) == 3 * 6 == r.counts["masks"]
    row = t[(t.frame == 2) & (t.mask_id == 0)].iloc[0]
    lab = r.labels[1]
    assert row.area == (lab == 0).sum()
    ys, xs = np.nonzero(lab == 0)
    assert list(row.bbox) == [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]
    np.testing.assert_allclose(np.asarray(row.feature, np.float32), r.features[1][0], atol=1e-3)


def test_empty_invalid_depth_no_masks_and_corrupt_frames_are_counted():
    rgb, d, inst = frames(5)
    rgb[1] = 0; d[1] = 0                                   # empty: nothing rendered
    d[2] = np.nan                                          # all-invalid depth
    inst[3] = -1                                           # nothing segmentable

    class Flaky:                                           # frame 4 is an unreadable chunk
        shape, dtype = rgb.shape, rgb.dtype

        def __getitem__(self, i):
            if i == 4:
                raise OSError("corrupt chunk")
            return rgb[i]

    enc = MeanColourEncoder()
    r = perceive(Flaky(), d, inst, SEG, enc, progress=False)
    c = r.counts
    assert (c["skipped_empty"], c["skipped_corrupt"], c["frames_invalid_depth"], c["frames_without_masks"]) == (1, 1, 1, 1)
    np.testing.assert_array_equal(r.frames, [0, 2, 3])
    assert (r.labels[2] == -1).all() and c["skipped_frames"] == [1, 4]
    assert enc.calls == [False, True]                      # frame 2 encoded without depth


def test_clear_errors_before_any_work():
    rgb, d, inst = frames(2)
    enc = MeanColourEncoder()
    with pytest.raises(UserError, match="0 frames"):
        perceive(rgb[:0], d[:0], inst[:0], SEG, enc)
    with pytest.raises(UserError, match="uint8"):
        perceive(rgb.astype(np.float32), d, inst, SEG, enc)
    with pytest.raises(UserError, match="depth has shape"):
        perceive(rgb, d[:, :10], inst, SEG, enc)
    with pytest.raises(UserError, match="instance buffer"):
        perceive(rgb, d, None, SEG, enc)
    with pytest.raises(UserError, match="frame_stride"):
        perceive(rgb, d, inst, SEG, enc, frame_stride=0)
    rgb[:] = 0; d[:] = 0
    with pytest.raises(UserError, match="all 2 sampled frames were skipped"):
        perceive(rgb, d, inst, SEG, enc, progress=False)
    assert enc.calls == []
