"""Up-front validation: bad config values fail before any stage runs, in one line; and the CLI's exit codes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.errors import UserError
from pipeline.runner import compose, run_target

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("override, match", [
    ("scene.camera.resolution_scale=-1", "scene.camera.resolution_scale=-1.0 must be > 0"),
    ("scene.camera.resolution_scale=0", "scene.camera.resolution_scale=0.0 must be > 0"),
    ("scene.camera.resolution_scale=0.0001", "gives a 0x0 image"),
    ("scene.camera.width=0", "scene.camera.width/height must be >= 1"),
    ("scene.camera.depth_max=-1", "depth_min/depth_max must satisfy"),
    ("scene.camera.depth_min=6", "depth_min/depth_max must satisfy"),
    ("scene.goals.camera.fx=0", "scene.goals.camera.fx/fy must be > 0"),
    ("explore.max_steps=0", "explore.max_steps=0 must be >= 1"),
    ("memory.codebook.k1=0", "k1 and k2 must be >= 1"),
    ("recon.frame_stride=0", "recon.frame_stride=0 must be >= 1"),
    ("perception.frame_stride=0", "perception.frame_stride=0 must be >= 1"),
    ("baseline.cell_m=0", "baseline.cell_m=0.0 must be > 0"),
    ("localize.top_k=0", "localize.top_k=0 must be >= 1"),
    ("eval.success_radius_m=-1", "eval.success_radius_m=-1.0 must be > 0"),
    ("runtime.verify=never", "runtime.verify must be one of small, full"),
    ("scene.goals.n_episodes=0", r"scene.goals.n_episodes=0 and subtasks_per_episode=\d+ must both be >= 1"),
    ("scene.goals.subtasks_per_episode=0", r"scene.goals.n_episodes=\d+ and subtasks_per_episode=0 must both be >= 1"),
    ("scene.goals.modality_weights=[0,0,0]", r"modality_weights=\[0.0, 0.0, 0.0\]: need three non-negative"),
    ("scene.goals.modality_weights=[1,-1,1]", r"need three non-negative weights"),
])
def test_bad_value_fails_before_any_stage(tmp_path, override, match):
    cfg = compose(["scene=tiny", f"paths.artifacts={tmp_path}", "runtime.progress=false", override])
    with pytest.raises(UserError, match=match) as ei:
        run_target(cfg, "score", report=lambda m: None)
    assert "\n" not in str(ei.value)
    assert not (tmp_path / "tiny").exists()  # nothing ran, nothing was written


@pytest.mark.parametrize("target", ["goals", "navigate", "score_nav"])
def test_a_goal_set_with_no_episodes_is_refused_before_any_stage(tmp_path, target):
    """``n_episodes=0`` used to reach navigate and die inside it (pandas: "No objects to concatenate")."""
    cfg = compose(["scene=tiny", f"paths.artifacts={tmp_path}", "runtime.progress=false", "scene.goals.n_episodes=0"])
    with pytest.raises(UserError, match="scene.goals.n_episodes=0 .*nothing to localize or navigate") as ei:
        run_target(cfg, target, report=lambda m: None)
    assert "\n" not in str(ei.value) and not (tmp_path / "tiny").exists()


def test_cli_no_episodes_is_one_line_exit_2(tmp_path):
    r = _cli(["stage=navigate", "scene=tiny", "scene.goals.n_episodes=0"], tmp_path)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "scene.goals.n_episodes=0" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "tiny").exists()


def test_artifacts_path_that_is_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    cfg = compose(["scene=tiny", f"paths.artifacts={f}"])
    with pytest.raises(UserError, match="is a file, not a folder"):
        run_target(cfg, "explore", report=lambda m: None)


def _cli(code_or_args, root, python_code=False):
    env = {**os.environ, "LAGMEMO_ARTIFACTS": str(root), "PYTHONPATH": str(REPO)}
    if python_code:
        cmd = [sys.executable, "-c", code_or_args]
    else:
        cmd = [sys.executable, "-m", "pipeline", *code_or_args, "runtime.progress=false"]
    return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)


def test_cli_invalid_camera_is_one_line_exit_2(tmp_path):
    r = _cli(["stage=score", "scene=tiny", "scene.camera.resolution_scale=-1"], tmp_path)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "resolution_scale" in r.stderr and "Traceback" not in r.stderr


_FULL_DISK = """
import errno, sys
from pipeline.store import ArtifactWriter
def full(self, name, table):
    open(self.path / f"{name}.parquet", "wb").write(b"partial")
    raise OSError(errno.ENOSPC, "No space left on device", str(self.path / f"{name}.parquet"))
ArtifactWriter.write_table = full
sys.argv = ["pipeline", "stage=goals", "scene=tiny", "runtime.progress=false"] + sys.argv[1:]
from pipeline.cli import app
app()
"""


def test_cli_full_disk_is_one_line_exit_3_and_leaves_no_tmp_dir(tmp_path):
    r = _cli(_FULL_DISK, tmp_path, python_code=True)
    assert r.returncode == 3, r.stderr
    last = r.stderr.strip().splitlines()
    assert len(last) == 1 and "Traceback" not in r.stderr, r.stderr
    assert last[0].startswith("stage failed: stage goals: OSError: No space left on device (") and "goals.parquet" in last[0]
    assert not list((tmp_path / "tiny" / "goals").glob("*.tmp-*"))
    assert not list((tmp_path / "tiny" / "goals").glob("*/manifest.json"))
    # with runtime.debug=true the traceback is shown
    r = subprocess.run([sys.executable, "-c", _FULL_DISK, "runtime.debug=true"], cwd=REPO, capture_output=True, text=True,
                       env={**os.environ, "LAGMEMO_ARTIFACTS": str(tmp_path), "PYTHONPATH": str(REPO)}, timeout=300)
    assert r.returncode != 0 and "Traceback" in r.stderr
