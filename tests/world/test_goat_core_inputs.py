"""Hostile GOAT-Core inputs: a .npz under a .npy name, integer depth and its unit rule,
export folders confined to the output folder."""

from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import UserError
from pipeline.world.goat_core import read_depth, read_recording, write_queries

from .test_goat_core import _small_recording


def test_npz_under_a_npy_name_is_one_line(tmp_path):
    folder = tmp_path / "rec"
    _, depth, _, intr = _small_recording(folder)
    with open(folder / "depth" / "img1.npy", "wb") as fh:  # np.savez would append .npz to a str name
        np.savez(fh, depth=depth[1])
    with pytest.raises(UserError, match=r"img1.npy: a .npz archive saved under a .npy name") as e:
        read_recording(folder, intr, progress=False)
    assert "\n" not in str(e.value)


def test_pickled_object_depth_is_refused_without_unpickling(tmp_path):
    p = tmp_path / "img0.npy"
    np.save(p, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(UserError, match=r"img0.npy: not a readable .npy depth array"):
        read_depth(p)


def test_integer_depth_needs_depth_scale(tmp_path):
    """uint16 millimetres: refused (naming scene.depth_scale) without a scale; with 0.001 it reads as
    the same metres as the float recording, to the millimetre."""
    folder = tmp_path / "rec"
    _, depth, _, intr = _small_recording(folder)
    mm = np.round(depth * 1000).astype(np.uint16)  # [F, H, W] millimetres
    for k in range(len(mm)):
        np.save(folder / "depth" / f"img{k}.npy", mm[k])
    with pytest.raises(UserError, match=r"img0.npy: integer depth \(uint16\); set scene.depth_scale") as e:
        read_recording(folder, intr, progress=False)
    assert "\n" not in str(e.value)
    rec = read_recording(folder, intr, progress=False, depth_scale=0.001)
    np.testing.assert_allclose(rec.depth, mm.astype(np.float32) * np.float32(0.001), rtol=0, atol=1e-6)
    assert np.abs(rec.depth - depth).max() <= 0.0005 + 1e-6


def test_float_depth_is_metres_and_a_scale_applies_to_it(tmp_path):
    p = tmp_path / "d.npy"
    np.save(p, np.array([[1500.0, 0.0]], np.float32))
    assert read_depth(p).tolist() == [[1500.0, 0.0]]
    np.testing.assert_allclose(read_depth(p, 0.001), [[1.5, 0.0]], rtol=1e-6)
    np.save(p, np.array([["a", "b"]]))
    with pytest.raises(UserError, match=r"dtype <U1; expected float metres"):
        read_depth(p)


@pytest.mark.parametrize("value, match", [(0.0, "must be a positive"), (-0.001, "must be a positive"),
                                          (float("nan"), "must be a positive")])
def test_depth_scale_validation(value, match):
    from omegaconf import OmegaConf

    from pipeline.world.config import SceneConfig, validate_scene

    sc = OmegaConf.structured(SceneConfig)
    sc.depth_scale = value
    with pytest.raises(UserError, match=rf"scene.depth_scale={value} {match}"):
        validate_scene(sc)


def test_depth_scale_enters_the_explore_key_not_the_goals_key(tmp_path):
    from pipeline.runner import compose, compute_keys, load_registry

    reg = load_registry(("explore", "goals"))
    base = compose(["scene=tiny", f"paths.artifacts={tmp_path}"])
    scaled = compose(["scene=tiny", f"paths.artifacts={tmp_path}", "scene.depth_scale=0.001"])
    k0 = {n: compute_keys(reg, base, n)[n] for n in ("explore", "goals")}
    k1 = {n: compute_keys(reg, scaled, n)[n] for n in ("explore", "goals")}
    assert k0["explore"] != k1["explore"] and k0["goals"] == k1["goals"]


@pytest.mark.parametrize("category", ["../../evil", "a/b", "..\\x"])
def test_write_queries_stays_inside_its_folder(tmp_path, category):
    goals = [{"goal_id": "e0_s00", "episode": 0, "subtask": 0, "category": "chair", "modality": "object",
              "query": "chair", "positions": [[0.0, 0.0, 0.0]], "image_index": -1},
             {"goal_id": "e0_s01", "episode": 0, "subtask": 1, "category": category, "modality": "object",
              "query": "x", "positions": [[0.0, 0.0, 0.0]], "image_index": -1}]
    out = tmp_path / "a" / "queries"
    with pytest.raises(UserError, match="cannot name a query folder"):
        write_queries(out, goals)
    assert not out.exists() and sorted(p.name for p in tmp_path.rglob("*")) == []  # nothing written anywhere


@pytest.mark.parametrize("scene_id", ["00000-../../x", "..", "/abs", "a b"])
def test_export_scene_id_is_confined(tmp_path, scene_id):
    from pipeline.world.export_goat import export_artifacts

    with pytest.raises(UserError, match="not a valid folder name"):
        export_artifacts(None, None, tmp_path / "out", scene_id)
    assert not any(tmp_path.iterdir())
