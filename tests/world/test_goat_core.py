"""GOAT-Core I/O: the real query folder, recording reader errors, export / read-back round trip."""

import logging
from pathlib import Path

import numpy as np
import pytest

from pipeline.camera import Intrinsics, habitat_to_c2w
from pipeline.config import resolve_path
from pipeline.errors import UserError
from pipeline.world.goat_core import (SCENE_IDS, queries_to_goals, read_poses, read_queries, read_recording,
                                      recording_dir, recording_layout, write_queries, write_recording)
from pipeline.world.goals import generate_goals
from pipeline.world.house import generate_house
from pipeline.world.config import ExploreConfig, SceneConfig
from pipeline.world.explore import explore_house

from .conftest import tiny_scene


def real_queries_dir() -> Path:
    """The configured default ``${paths.shared}/goat-core/queries`` (env LAGMEMO_SHARED or ../shared)."""
    import os

    shared = os.environ.get("LAGMEMO_SHARED", "../shared")
    return resolve_path(SceneConfig().queries_dir.replace("${paths.shared}", shared))


def test_real_query_folder_counts():
    qdir = real_queries_dir()
    assert qdir.is_dir(), f"real GOAT-Core queries expected at {qdir}"
    qs = [q for sid in SCENE_IDS.values() for q in read_queries(qdir, sid)]
    assert len(qs) == 240
    mods = [q.modality for q in qs]
    assert (mods.count("object"), mods.count("text"), mods.count("image")) == (82, 81, 77)
    assert sum(len(q.positions) > 1 for q in qs) == 55
    assert all(q.positions.shape[1] == 3 and np.isfinite(q.positions).all() for q in qs)
    # folder names with spaces keep their category; 3 episodes x 20 subtasks per scene
    assert any(q.category == "washing machine" for q in qs)
    for sid in SCENE_IDS.values():
        sq = read_queries(qdir, sid)
        assert sorted({q.episode for q in sq}) == [0, 1, 2] and len(sq) == 60


def test_missing_goal_images_are_unscorable_with_a_warning(caplog):
    qs = read_queries(real_queries_dir(), SCENE_IDS["5cd"])
    with caplog.at_level(logging.WARNING):
        rows, imgs = queries_to_goals(qs)
    img = [r for r in rows if r["modality"] == "image"]
    assert img and all(not r["scorable"] and "goal image missing" in r["note"] for r in img)
    assert all(r["scorable"] for r in rows if r["modality"] != "image")
    assert imgs["missing_images"] == len(img) and imgs["rgb"] is None
    assert "excluded from scoring" in caplog.text


def test_pose_file_conversion(tmp_path):
    # "idx qw qx qy qz px py pz"; identity quaternion: Habitat camera looks along -z; RDF c2w has z axis = -z world
    (tmp_path / "local_pos.txt").write_text("0 1 0 0 0 1.0 0.88 2.0\n1 0.7071067811865476 0 0.7071067811865476 0 0 1 0\n")
    poses = read_poses(tmp_path / "local_pos.txt")
    c2w = poses.c2w
    assert poses.idx.tolist() == [0, 1] and poses.order == "wxyz"
    np.testing.assert_allclose(c2w[0, :3, 2], [0, 0, -1])
    np.testing.assert_allclose(c2w[0, :3, 1], [0, -1, 0])
    np.testing.assert_allclose(c2w[0, :3, 3], [1.0, 0.88, 2.0])
    np.testing.assert_allclose(c2w[1, :3, 2], [-1, 0, 0], atol=1e-12)  # 90 deg left: looks along -x


def _small_recording(folder: Path, n=3, h=6, w=8):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (n, h, w, 3), dtype=np.uint8)
    depth = rng.uniform(0.6, 4.0, (n, h, w)).astype(np.float32)
    q = np.array([[0, np.sin(a / 2), 0, np.cos(a / 2)] for a in np.linspace(0, 2, n)])
    c2w = habitat_to_c2w(q, rng.normal(size=(n, 3)))
    write_recording(folder, rgb, depth, c2w)
    return rgb, depth, c2w, Intrinsics(w, h, 5.0, 5.0, (w - 1) / 2, (h - 1) / 2)


def test_recording_write_read_roundtrip(tmp_path):
    folder = tmp_path / "00000-abc" / "0"
    rgb, depth, c2w, intr = _small_recording(folder)
    assert recording_dir(tmp_path, "00000-abc", "0") == folder
    rec = read_recording(folder, intr, progress=False)
    np.testing.assert_array_equal(rec.rgb, rgb)
    np.testing.assert_array_equal(rec.depth, depth)
    np.testing.assert_allclose(rec.c2w, c2w, atol=1e-12)
    half = read_recording(recording_layout(folder, stride=2), intr, scale=0.5, progress=False)
    assert half.rgb.shape == (2, 3, 4, 3) and half.intrinsics.width == 4 and half.frame_ids.tolist() == [0, 2]


def test_recording_errors_name_the_file(tmp_path):
    with pytest.raises(UserError, match=r"expected .*dataset/abc/local_pos.txt.*download") as e:
        recording_dir(tmp_path, "00000-abc", "0")
    for layout in ("dataset/abc", "/abc,", "00000-abc/0", "/abc/0", "dataset/00000-abc/0", "dataset/abc/0"):
        assert layout in str(e.value)                      # every layout tried is named
    folder = tmp_path / "rec"
    _, _, _, intr = _small_recording(folder)
    lines = (folder / "local_pos.txt").read_text().splitlines()
    (folder / "local_pos.txt").write_text("\n".join(lines[:2]) + "\n")
    with pytest.raises(UserError, match=r"local_pos.txt: 2 poses but 3 RGB frames"):
        read_recording(folder, intr, progress=False)
    (folder / "local_pos.txt").write_text("\n".join(lines) + "\n")
    d = np.load(folder / "depth" / "img1.npy")
    d[2, 3] = np.nan
    np.save(folder / "depth" / "img1.npy", d)
    with pytest.raises(UserError, match=r"img1.npy: depth has NaN/inf"):
        read_recording(folder, intr, progress=False)
    d[2, 3] = np.inf
    np.save(folder / "depth" / "img1.npy", d)
    with pytest.raises(UserError, match=r"img1.npy"):
        read_recording(folder, intr, progress=False)
    (folder / "local_pos.txt").write_text("0 1 0 0 0 nan 0 0\n")
    with pytest.raises(UserError, match=r"local_pos.txt:1: pose has NaN"):
        read_poses(folder / "local_pos.txt")


def test_procedural_scene_export_roundtrip(tmp_path):
    """Exporting a procedural scene as GOAT-Core files and reading them back gives the same
    frames, poses and goals."""
    sc = tiny_scene()
    house = generate_house(sc)
    res = explore_house(house, sc, ExploreConfig(max_steps=12), progress=False)
    sc.goals.n_episodes = 1
    rows, imgs = generate_goals(house, sc, progress=False)
    rec_dir = write_recording(tmp_path / "00000-tinys0" / "0", res.rgb, res.depth.astype(np.float32), res.c2w)
    write_queries(tmp_path / "queries" / "tinys0", rows, imgs["rgb"])

    rec = read_recording(recording_dir(tmp_path, "00000-tinys0", "0"), res.intrinsics, progress=False)
    np.testing.assert_array_equal(rec.rgb, res.rgb)
    np.testing.assert_array_equal(rec.depth.astype(np.float16), res.depth)
    np.testing.assert_allclose(rec.c2w, res.c2w, atol=1e-12)

    back = read_queries(tmp_path / "queries", "00000-tinys0")
    g2, im2 = queries_to_goals(back)
    assert len(g2) == len(rows)
    for a, b in zip(rows, g2):
        assert (a["episode"], a["subtask"], a["modality"], a["category"], a["query"]) == \
               (b["episode"], b["subtask"], b["modality"], b["category"], b["query"])
        np.testing.assert_allclose(np.asarray(b["positions"]), np.asarray(a["positions"]), atol=1e-12)
        assert b["scorable"]
        if a["modality"] == "image":
            np.testing.assert_array_equal(im2["rgb"][b["image_index"]], imgs["rgb"][a["image_index"]])
