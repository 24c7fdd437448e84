"""GOAT-Core recordings written by hand from Habitat's conventions (not by the project's exporter).

Habitat: world y up; the RUB camera looks along its -z, y up; a yaw of theta about +y turns left
(forward = (-sin theta, 0, -cos theta)); ``local_pos.txt`` holds "idx qw qx qy qz px py pz" (globalpose,
w first). The truth of a pixel (u, v) at z-depth d is computed here with explicit matrices, without
``pipeline.camera``; the reader's camera-to-world then back-projects with ``pipeline.camera.backproject``.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.camera import Intrinsics, backproject, camera_up_world, habitat_to_c2w, quat_reorder
from pipeline.errors import UserError
from pipeline.world.config import SceneConfig
from pipeline.world.goat_core import (SCENE_IDS, pose_order_of, read_poses, read_recording, recording_dir,
                                      recording_layout, resolve_recording, short_id)

REPO = Path(__file__).resolve().parents[2]
INTR = Intrinsics(9, 7, 4.0, 4.0, 4.0, 3.0)       # odd size: the image centre (4, 3) is a pixel centre
N = 12                                            # img1 .. img12: natural order differs from lexicographic


def rot_y(a: float) -> np.ndarray:
    """Habitat yaw: rotation by ``a`` radians about world +y (positive turns left)."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_x(a: float) -> np.ndarray:
    """Habitat pitch: rotation by ``a`` radians about the camera's +x (positive looks up)."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def quat_wxyz(yaw: float, pitch: float = 0.0) -> np.ndarray:
    """(w, x, y, z) of rot_y(yaw) @ rot_x(pitch), multiplied out by hand."""
    cy, sy, cp, sp = np.cos(yaw / 2), np.sin(yaw / 2), np.cos(pitch / 2), np.sin(pitch / 2)
    return np.array([cy * cp, cy * sp, sy * cp, -sy * sp])


def habitat_truth(intr: Intrinsics, depth: float, yaw: float, pos, pitch: float = 0.0) -> np.ndarray:
    """World points [H, W, 3] of every pixel at z-depth ``depth`` for the Habitat camera (yaw, pitch, pos)."""
    u, v = np.meshgrid(np.arange(intr.width, dtype=float), np.arange(intr.height, dtype=float))
    p_rub = np.stack([(u - intr.cx) / intr.fx * depth, -(v - intr.cy) / intr.fy * depth,
                      np.full_like(u, -depth)], -1)                    # [H, W, 3] camera RUB
    return p_rub @ (rot_y(yaw) @ rot_x(pitch)).T + np.asarray(pos, float)


def colour(i: int) -> np.ndarray:
    return np.array([10 * i + 5, 200 - 10 * i, (37 * i) % 256], np.uint8)


def frames(n: int = N):
    rng = np.random.default_rng(7)
    yaws = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + 0.1      # a full turn, no yaw is a multiple of 90 deg
    pos = np.c_[rng.uniform(-3, 3, n), np.full(n, 0.88) + rng.uniform(-0.01, 0.01, n), rng.uniform(-3, 3, n)]
    depths = 1.0 + 0.2 * np.arange(n)                                   # constant per frame, 1.0 .. 3.2 m
    return yaws, pos, depths


def write_habitat_recording(folder: Path, yaws, pos, depths, intr: Intrinsics = INTR, order: str = "wxyz",
                            colour_dir: str = "images", first_idx: int = 1, extra_lines: int = 1,
                            hw1: bool = True, pitches=None, quats=None) -> Path:
    """Write files as the LagMemo recorder does: img<k>.png / img<k>.npy with k from ``first_idx``,
    one "idx q q q q px py pz" line per frame in ``order`` plus ``extra_lines`` trailing lines."""
    (folder / colour_dir).mkdir(parents=True)
    (folder / "depth").mkdir()
    n = len(yaws)
    pitches = np.zeros(n) if pitches is None else pitches
    lines = []
    for i in range(n + extra_lines):
        j = min(i, n - 1)
        q = quat_wxyz(yaws[j], pitches[j]) if quats is None else quats[j]
        q = q if order == "wxyz" else np.r_[q[1:], q[:1]]
        lines.append(" ".join(f"{v:.9f}" for v in [first_idx + i, *q, *pos[j]]))
    for i in range(n):
        k = first_idx + i
        img = np.broadcast_to(colour(i), (intr.height, intr.width, 3))
        cv2.imwrite(str(folder / colour_dir / f"img{k}.png"), np.ascontiguousarray(img[..., ::-1]))
        d = np.full((intr.height, intr.width), depths[i], np.float32)
        np.save(folder / "depth" / f"img{k}.npy", d[..., None] if hw1 else d)
    (folder / "local_pos.txt").write_text("\n".join(lines) + "\n")
    return folder


def goat_scene(name: str = "5cd", **kw) -> SceneConfig:
    return SceneConfig(name=name, kind="goat_core", full_id=SCENE_IDS[name], **kw)


def assert_backprojects(rec, yaws, pos, depths, tol_m: float, pitches=None):
    for j, i in enumerate(rec.frame_ids):
        pitch = 0.0 if pitches is None else pitches[i]
        truth = habitat_truth(rec.intrinsics, depths[i], yaws[i], pos[i], pitch)
        got = backproject(rec.depth[j], rec.intrinsics, rec.c2w[j])
        assert np.abs(got - truth).max() < tol_m, f"frame {i}"


def test_handmade_recording_backprojects_every_pixel(tmp_path, caplog):
    """dataset/5cd, images/, idx from 1, one extra pose line, [H, W, 1] depth, 12 frames."""
    yaws, pos, depths = frames()
    folder = write_habitat_recording(tmp_path / "dataset" / "5cd", yaws, pos, depths)
    layout = resolve_recording(tmp_path, goat_scene())
    assert layout.folder == folder
    assert [p.name for p in layout.rgb] == [f"img{k}.png" for k in range(1, N + 1)]   # img2 before img10
    with caplog.at_level(logging.INFO):
        rec = read_recording(layout, INTR, progress=False)
    assert "1 pose lines beyond the 12 frames are ignored" in caplog.text
    assert "quaternion order wxyz" in caplog.text
    assert rec.pose_order == "wxyz" and rec.poses_ignored == 1
    assert rec.frame_ids.tolist() == list(range(N)) and rec.depth.shape == (N, 7, 9)
    for i in range(N):                                               # colour of frame i pairs with line i
        assert (rec.rgb[i] == colour(i)).all()
    assert_backprojects(rec, yaws, pos, depths, tol_m=1e-3)
    for i in range(N):                                               # the image centre: d metres straight ahead
        centre = backproject(rec.depth[i], INTR, rec.c2w[i])[3, 4]
        ahead = pos[i] + depths[i] * np.array([-np.sin(yaws[i]), 0.0, -np.cos(yaws[i])])
        np.testing.assert_allclose(centre, ahead, atol=1e-3)


def test_auto_detects_a_w_last_file_and_forcing_w_first_on_it_is_far_off(tmp_path, caplog):
    yaws, pos, depths = frames()
    folder = write_habitat_recording(tmp_path / "rec", yaws, pos, depths, order="xyzw", colour_dir="rgb",
                                     first_idx=0, extra_lines=0, hw1=False)
    rec = read_recording(folder, INTR, progress=False)
    assert rec.pose_order == "xyzw" and rec.poses_ignored == 0
    assert_backprojects(rec, yaws, pos, depths, tol_m=1e-3)
    with caplog.at_level(logging.WARNING):
        wrong = read_recording(folder, INTR, pose_order="wxyz", progress=False)
    assert "12 of 12 cameras are not upright" in caplog.text
    # the failure mode of the issue: a yaw-only pose read in the wrong order is a 180-degree flip
    np.testing.assert_allclose(camera_up_world(wrong.c2w)[:, 1], -1.0, atol=1e-6)
    with pytest.raises(AssertionError):
        assert_backprojects(wrong, yaws, pos, depths, tol_m=0.5)


def test_pitched_cameras_still_read_w_first(tmp_path):
    """Look up / down by the paper's 30 degrees stays inside the 45-degree upright tolerance."""
    yaws, pos, depths = frames(6)
    pitches = np.deg2rad([0, 30, -30, 20, -10, 0])
    folder = write_habitat_recording(tmp_path / "rec", yaws, pos, depths, pitches=pitches)
    rec = read_recording(folder, INTR, progress=False)
    assert rec.pose_order == "wxyz"
    assert_backprojects(rec, yaws, pos, depths, tol_m=1e-3, pitches=pitches)


def test_auto_fails_when_no_order_is_upright(tmp_path):
    yaws, pos, depths = frames(3)
    roll90 = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])   # 90 deg roll about the optical axis
    folder = write_habitat_recording(tmp_path / "rec", yaws, pos, depths, quats=[roll90] * 3)
    with pytest.raises(UserError, match=r"local_pos.txt: neither quaternion order gives upright cameras") as e:
        read_recording(folder, INTR, progress=False)
    assert "\n" not in str(e.value) and "line 1: up axis 90 / 90 deg" in str(e.value)
    assert read_recording(folder, INTR, pose_order="wxyz", progress=False).pose_order == "wxyz"   # forced: read


def test_auto_fails_when_lines_disagree(tmp_path):
    yaws, pos, depths = frames(4)
    folder = write_habitat_recording(tmp_path / "rec", yaws, pos, depths, extra_lines=0)
    lines = (folder / "local_pos.txt").read_text().splitlines()
    v = lines[3].split()
    lines[3] = " ".join([v[0], v[2], v[3], v[4], v[1], *v[5:]])      # line 4 written x y z w
    (folder / "local_pos.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(UserError, match=r"local_pos.txt: the pose lines disagree.*3 of 4.*e.g. line 1.*1 only "
                                        r"read w last \(e.g. line 4\)") as e:
        read_recording(folder, INTR, progress=False)
    assert "\n" not in str(e.value)


@settings(max_examples=60, deadline=None)
@given(yaw=st.floats(-np.pi, np.pi), pitch=st.floats(-np.pi / 6, np.pi / 6), sign=st.sampled_from([1.0, -1.0]),
       pos=st.tuples(*[st.floats(-50, 50)] * 3))
def test_auto_order_and_conversion_match_habitat(yaw, pitch, sign, pos):
    """For any yaw, pitch within +-30 deg and quaternion sign: auto finds the order the line was written
    in, and the camera-to-world is Habitat's [R | p] with the camera axes flipped to RDF."""
    q = sign * quat_wxyz(yaw, pitch)
    expect = np.eye(4)
    expect[:3, :3] = rot_y(yaw) @ rot_x(pitch) @ np.diag([1.0, -1.0, -1.0])
    expect[:3, 3] = pos
    for order, written in (("wxyz", q), ("xyzw", np.r_[q[1:], q[:1]])):
        found = pose_order_of(written[None], np.array([1]), Path("local_pos.txt"))
        assert found == order
        np.testing.assert_allclose(habitat_to_c2w(quat_reorder(written, found), pos), expect, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(q=st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda t: np.linalg.norm(t) > 1e-3))
def test_the_two_orders_give_opposite_up_axes(q):
    """Why one line can never be upright both ways: up_y(w first) = -up_y(w last) for any unit quaternion."""
    q = np.asarray(q) / np.linalg.norm(q)
    up = [camera_up_world(habitat_to_c2w(quat_reorder(q, o), np.zeros(3)))[1] for o in ("wxyz", "xyzw")]
    assert abs(up[0] + up[1]) < 1e-9


def test_trailing_pose_lines_are_not_parsed(tmp_path, caplog):
    """Lines beyond the frame count are ignored like the reference does, even a truncated last line."""
    yaws, pos, depths = frames(3)
    folder = write_habitat_recording(tmp_path / "rec", yaws, pos, depths, extra_lines=2)
    with open(folder / "local_pos.txt", "a") as f:
        f.write("\n6 0.70710\n")
    with caplog.at_level(logging.WARNING):
        rec = read_recording(folder, INTR, progress=False)
    assert rec.poses_ignored == 3 and "3 pose lines beyond the 3 frames" in caplog.text
    assert_backprojects(rec, yaws, pos, depths, tol_m=1e-3)
    with pytest.raises(UserError, match=r"local_pos.txt:7: expected 'idx qw qx qy qz px py pz'"):
        read_poses(folder / "local_pos.txt")                      # without a frame count every line is parsed


def test_unknown_pose_order_is_an_error(tmp_path):
    yaws, pos, depths = frames(2)
    folder = write_habitat_recording(tmp_path / "rec", yaws, pos, depths)
    with pytest.raises(UserError, match=r"scene.pose_order='qwxyz' is not known; use auto, wxyz"):
        read_poses(folder / "local_pos.txt", "qwxyz")
    with pytest.raises(UserError, match=r"scene.upright_tol_deg=90"):
        read_poses(folder / "local_pos.txt", "auto", 90.0)


def test_layouts_and_the_files_the_reader_reads(tmp_path):
    yaws, pos, depths = frames(5)
    assert short_id(SCENE_IDS["Tee"]) == "Tee" and short_id("00000-tinys0") == "tinys0"
    # both case variants of the short id; lower case first
    write_habitat_recording(tmp_path / "a" / "dataset" / "Nfv", yaws, pos, depths)
    assert recording_dir(tmp_path / "a", SCENE_IDS["Nfv"]) == tmp_path / "a" / "dataset" / "Nfv"
    write_habitat_recording(tmp_path / "a" / "dataset" / "nfv", yaws, pos, depths)
    assert recording_dir(tmp_path / "a", SCENE_IDS["Nfv"]) == tmp_path / "a" / "dataset" / "nfv"
    write_habitat_recording(tmp_path / "b" / "dataset" / "TEEsavR23oF" / "2", yaws, pos, depths)   # hash layout
    assert recording_dir(tmp_path / "b", SCENE_IDS["Tee"], "2") == tmp_path / "b" / "dataset" / "TEEsavR23oF" / "2"
    # rgb/ wins over images/ (as in the reference); stride and max_frames select the files read
    folder = tmp_path / "a" / "dataset" / "nfv"
    (folder / "rgb").mkdir()
    for k in range(1, 6):
        (folder / "images" / f"img{k}.png").rename(folder / "rgb" / f"img{k}.png")
    layout = resolve_recording(tmp_path / "a", goat_scene("Nfv", frame_stride=2, max_frames=2))
    assert layout.files() == [folder / "local_pos.txt", folder / "rgb" / "img1.png", folder / "rgb" / "img3.png",
                              folder / "depth" / "img1.npy", folder / "depth" / "img3.npy"]
    rec = read_recording(layout, INTR, progress=False)
    assert rec.frame_ids.tolist() == [0, 2] and (rec.rgb[1] == colour(2)).all()


def test_bad_recordings_are_one_line_errors_naming_the_file(tmp_path):
    yaws, pos, depths = frames(4)
    folder = write_habitat_recording(tmp_path / "rec", yaws, pos, depths, extra_lines=0)

    def error(match):
        with pytest.raises(UserError, match=match) as e:
            read_recording(folder, INTR, progress=False)
        assert "\n" not in str(e.value)

    lines = (folder / "local_pos.txt").read_text()
    (folder / "local_pos.txt").write_text("\n".join(lines.splitlines()[:3]) + "\n")
    error(r"local_pos.txt: 3 poses but 4 RGB frames in .*images")
    (folder / "local_pos.txt").write_text(lines)
    (folder / "depth" / "img3.npy").rename(tmp_path / "img3.npy")
    error(r"images/img3.png: colour frame without its depth file .*depth/img3.npy")
    (tmp_path / "img3.npy").rename(folder / "depth" / "img3.npy")
    good = (folder / "images" / "img2.png").read_bytes()
    (folder / "images" / "img2.png").write_bytes(b"not a png")
    error(r"images/img2.png: not a readable PNG image")
    (folder / "images" / "img2.png").write_bytes(good)
    (folder / "depth" / "img4.npy").write_bytes(b"garbage")
    error(r"depth/img4.npy: not a readable .npy depth array")
    np.save(folder / "depth" / "img4.npy", np.ones((3, 3), np.float32))
    error(r"images/img4.png: image 9x7, depth img4.npy shape \(3, 3\)")
    (folder / "images").rename(folder / "colour")
    with pytest.raises(UserError, match=r"rec: no colour folder rgb/ or images/"):
        recording_layout(folder)


def test_explore_cli_reads_the_reference_layout(tmp_path, monkeypatch):
    """The end-to-end check of the GOAT-Core reader on a small recording: ``python -m pipeline stage=explore scene=5cd
    paths.goat_core=<Goat-core>`` on dataset/5cd (w first, images/, idx from 1, one extra line); the
    trajectory's camera-to-world back-projects every pixel within 2 cm of the Habitat truth."""
    from pipeline.runner import compose, run_target
    from pipeline.world.tables import c2w_from_trajectory

    intr = Intrinsics(64, 48, 38.819, 38.819, 31.5, 23.5)             # the GOAT-Core camera at 1/10 size
    yaws, pos, depths = frames()
    write_habitat_recording(tmp_path / "Goat-core" / "dataset" / "5cd", yaws, pos, depths, intr=intr)
    over = ["stage=explore", "scene=5cd", f"paths.goat_core={tmp_path / 'Goat-core'}",
            f"paths.artifacts={tmp_path / 'art'}", "runtime.progress=false", "scene.camera.width=64",
            "scene.camera.height=48", "scene.camera.fx=38.819", "scene.camera.fy=38.819", "scene.camera.cx=31.5",
            "scene.camera.cy=23.5", "scene.camera.resolution_scale=0.5"]
    monkeypatch.delenv("SAM_CHECKPOINT", raising=False)
    with pytest.raises(UserError, match=r"sam needs a local checkpoint"):   # perceive's preflight wants weights,
        run_target(compose([*over[1:], "stage=perceive"]), "perceive", report=lambda m: None)
    env = {**os.environ, "PYTHONPATH": str(REPO)}                          # explore needs none
    r = subprocess.run([sys.executable, "-m", "pipeline", *over], cwd=REPO, env=env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "1 pose lines beyond the 12 frames are ignored" in r.stderr + r.stdout
    ex = run_target(compose(over), "explore", report=lambda m: None)["explore"]   # the CLI's cached artifact
    assert ex.attrs["pose_order"] == "wxyz" and ex.attrs["pose_lines_ignored"] == 1
    got_intr = Intrinsics.from_dict(ex.attrs["intrinsics"])
    assert (got_intr.width, got_intr.height) == (32, 24)
    c2w = c2w_from_trajectory(ex.arrow("trajectory"))
    depth = np.asarray(ex.zarr("frames")["depth"], np.float64)          # float16 on disk
    assert len(c2w) == len(depth) == N
    for i in range(N):
        truth = habitat_truth(got_intr, depths[i], yaws[i], pos[i])
        assert np.abs(backproject(depth[i], got_intr, c2w[i]) - truth).max() < 0.02
