"""Goals are encoded only from what a user gives: the query words and the RGB goal picture.

Every test fills the ground-truth columns (category, positions, instance ids, split, note) and the
goal view's depth / instance buffers with garbage, asserts the garbage is there, and asserts the
encodings equal those of the clean goals.
"""

import numpy as np
import pandas as pd
import pytest

from pipeline.eval.localize import USER_COLUMNS, encode_goals, goal_text, user_goals


class RecordingEncoder:
    """Deterministic fake encoder that records every argument it receives."""

    dim = 8
    name = "recording"

    def __init__(self, reads_instance_buffer=False):
        self.reads_instance_buffer = reads_instance_buffer
        self.texts, self.images = [], []

    def _vec(self, key: bytes) -> np.ndarray:
        return np.random.default_rng(list(key[:64]) or [0]).normal(size=self.dim).astype(np.float32)

    def encode_text(self, texts):
        self.texts += list(texts)
        return np.stack([self._vec(t.encode()) for t in texts])

    def encode_image(self, rgb, instance=None, depth=None):
        self.images.append({"instance": instance, "depth": depth})
        key = np.asarray(rgb, np.uint8).tobytes()
        if instance is not None:
            key += np.asarray(instance).tobytes()
        if depth is not None:
            key += np.asarray(depth, np.float32).tobytes()
        return self._vec(bytes(np.frombuffer(key, np.uint8)[::7]))


def _goals():
    return pd.DataFrame({
        "goal_id": ["o_syn", "o_seen", "t", "i"], "episode": [0, 0, 0, 0], "subtask": [0, 1, 2, 3],
        "modality": ["object", "object", "text", "image"],
        "query": ["sofa", "chair", "the big red leather sofa", "couch"],
        "category": ["couch", "chair", "couch", "couch"],
        "positions": [[[1.0, 0.0, 1.0]], [[2.0, 0.0, 2.0]], [[1.0, 0.0, 1.0]], [[1.0, 0.0, 1.0]]],
        "instance_ids": [[3], [4], [3], [3]], "split": ["synonym", "seen", "synonym", "synonym"],
        "image_index": [-1, -1, -1, 0], "scorable": [True, True, True, True], "note": ["", "", "", ""]})


def _images(rng):
    return {"rgb": rng.integers(0, 255, (1, 6, 8, 3), dtype=np.uint8),
            "depth": rng.uniform(0.5, 4, (1, 6, 8)).astype(np.float16),
            "instance": rng.integers(0, 5, (1, 6, 8)).astype(np.int32)}


def _garbage(goals, imgs, rng):
    bad = goals.copy()
    bad["category"] = ["zebra", "giraffe", "okapi", "walrus"]
    bad["positions"] = [[[99.0, 9.0, -99.0]]] * 4
    bad["instance_ids"] = [[12345]] * 4
    bad["split"] = ["nonsense"] * 4
    bad["note"] = ["garbage"] * 4
    bimgs = {"rgb": imgs["rgb"].copy(), "depth": rng.uniform(50, 60, imgs["depth"].shape).astype(np.float16),
             "instance": imgs["instance"]}
    return bad, bimgs


@pytest.mark.parametrize("reads", [False, True])
def test_encodings_ignore_ground_truth_columns_and_goal_depth(reads):
    rng = np.random.default_rng(0)
    goals, imgs = _goals(), _images(rng)
    bad, bimgs = _garbage(goals, imgs, rng)
    # the garbage is really there
    assert (bad["category"] != goals["category"]).all() and (bad["split"] != goals["split"]).all()
    assert not np.allclose(np.asarray(bimgs["depth"], np.float32), np.asarray(imgs["depth"], np.float32))
    e1, e2 = RecordingEncoder(reads), RecordingEncoder(reads)
    a, b = encode_goals(goals, imgs, e1), encode_goals(bad, bimgs, e2)
    np.testing.assert_array_equal(a.embedding, b.embedding)
    assert a.goal_ids == b.goal_ids == ["o_syn", "o_seen", "t", "i"]
    # object goals are asked by their query words (the synonym "sofa"), never the category "couch"
    assert e1.texts == ["sofa", "chair", "the big red leather sofa"] == e2.texts
    # the goal picture reaches the encoder without depth; the instance buffer only when declared
    assert all(r["depth"] is None for r in e1.images + e2.images)
    assert all((r["instance"] is not None) == reads for r in e1.images)


def test_encoder_without_the_declaration_gets_no_instance_buffer():
    class Bare(RecordingEncoder):
        pass

    enc = Bare()
    del enc.reads_instance_buffer
    assert not hasattr(enc, "reads_instance_buffer")
    encode_goals(_goals(), _images(np.random.default_rng(1)), enc)
    assert enc.images and enc.images[0]["instance"] is None


def test_image_goal_label_text_is_not_used():
    rng = np.random.default_rng(2)
    goals, imgs = _goals(), _images(rng)
    other = goals.copy()
    other.loc[other["modality"] == "image", "query"] = "a completely different label"
    a = encode_goals(goals, imgs, RecordingEncoder())
    b = encode_goals(other, imgs, RecordingEncoder())
    np.testing.assert_array_equal(a.embedding[3], b.embedding[3])


def test_user_view_and_goal_text():
    g = _goals()
    u = user_goals(g)
    assert set(u.columns) <= set(USER_COLUMNS)
    assert not {"category", "positions", "instance_ids", "split", "note"} & set(u.columns)
    assert goal_text(g.iloc[0]) == "sofa" and goal_text(g.iloc[0], "a photo of a {}") == "a photo of a sofa"
    assert goal_text(g.iloc[2]) == g.iloc[2]["query"]


def test_tinyvlm_image_goal_is_rgb_only():
    """tinyvlm's image-goal geometry numbers without depth are the documented neutral values."""
    from pipeline.perception.tinyvlm import prepare_image

    rgb = np.random.default_rng(3).integers(0, 255, (12, 16, 3), dtype=np.uint8)
    _, g = prepare_image(rgb, None, 8)
    _, gd = prepare_image(rgb, np.full((12, 16), 2.0, np.float32), 8)
    np.testing.assert_allclose(g[0, 5:], 0.0)          # log depth, valid flag, metric sizes: neutral
    assert gd[0, 6] == 1.0 and not np.allclose(g, gd)   # with depth they would differ
