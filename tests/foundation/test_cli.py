"""The command line on the real stage graph: one-line errors, status, caching through the CLI."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def cli(*args, root, timeout=300):
    env = {**os.environ, "LAGMEMO_ARTIFACTS": str(root), "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "pipeline", *args, "runtime.progress=false"], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_unknown_stage_is_one_line_error(tmp_path):
    r = cli("stage=nosuch", "scene=tiny", root=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "unknown stage 'nosuch'" in r.stderr
    assert "Traceback" not in r.stderr
    assert not any(tmp_path.iterdir()) or not (tmp_path / "tiny").exists()


def test_override_typo_is_an_error(tmp_path):
    r = cli("stage=explore", "scene=tiny", "memory.codebok.k1=3", root=tmp_path)
    assert r.returncode != 0 and "memory.codebok" in r.stderr
    assert not (tmp_path / "tiny").exists()


def test_unknown_scene_is_an_error(tmp_path):
    r = cli("stage=explore", "scene=nosuch", root=tmp_path)
    assert r.returncode != 0 and "scene/nosuch" in r.stderr


def test_missing_goat_core_data_names_the_path(tmp_path):
    missing = tmp_path / "no-goat-data"
    r = cli("stage=explore", "scene=5cd", f"paths.goat_core={missing}", root=tmp_path)
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip().splitlines()[-1]
    assert str(missing) in line and "Traceback" not in r.stderr
    assert not list((tmp_path / "5cd").rglob("manifest.json")) if (tmp_path / "5cd").exists() else True


def test_status_then_run_then_cached(tmp_path):
    r = cli("status", "scene=tiny", "stage=explore", root=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "explore" in r.stdout and "False" in r.stdout
    r = cli("stage=goals", "scene=tiny", root=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "[goals] computing" in r.stderr + r.stdout
    r = cli("stage=goals", "scene=tiny", "runtime.device=cpu", "runtime.workers=1", root=tmp_path)
    assert r.returncode == 0 and "[goals] cached" in r.stderr + r.stdout
    r = cli("status", "scene=tiny", "stage=goals", root=tmp_path)
    assert "True" in r.stdout


def test_sigkill_during_real_explore_stage(tmp_path):
    """Kill the real explore stage mid-write: nothing complete is left, the rerun computes it."""
    import signal
    import time

    env = {**os.environ, "LAGMEMO_ARTIFACTS": str(tmp_path), "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "stage=explore", "scene=tiny", "runtime.progress=false"],
                            cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    stage_dir = tmp_path / "tiny" / "explore"
    t0 = time.time()
    while not list(stage_dir.glob("*.tmp-*")) and time.time() - t0 < 120 and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, "explore finished before it could be killed"
    time.sleep(0.5)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not list(stage_dir.glob("*/manifest.json"))
    r = cli("stage=explore", "scene=tiny", root=tmp_path)
    assert r.returncode == 0 and "[explore] computing" in r.stderr + r.stdout
    (done,) = [p for p in stage_dir.iterdir() if (p / "manifest.json").is_file()]
    assert not list(stage_dir.glob("*.tmp-*"))
    import zarr

    assert zarr.open_group(str(done / "frames.zarr"), mode="r")["rgb"].shape[0] > 0
