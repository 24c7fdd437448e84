"""Config errors through the real CLI: one line naming the key and the allowed values or the
nearest valid key, exit 2, nothing computed and no artifact folder created."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.errors import UserError
from pipeline.overrides import check_override, override_args
from pipeline.runner import compose, run_target

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("override, expect", [
    ("memory.codebook.k1=abc", ["memory.codebook.k1='abc'", "Integer"]),
    ("scene=doesnotexist", ["scene=doesnotexist", "choose one of", "tiny", "demo"]),
    ("memory=fsat", ["memory=fsat", "choose one of autoencoder, default, fast", "did you mean fast?"]),
    ("foo=1", ["unknown config key 'foo'"]),
    ("+foo=1", ["unknown config key 'foo'", "leading +"]),
    ("+memory.codebook.k1_typo=5", ["unknown config key 'memory.codebook.k1_typo'", "did you mean memory.codebook.k1?"]),
    ("scene.seed=-5", ["scene.seed=-5 must be >= 0"]),
    ("scene.camera.resolution_scale=nan", ["scene.camera.resolution_scale=nan is not a number"]),
])
def test_cli_config_error_is_one_line_exit_2_nothing_computed(tmp_path, override, expect):
    env = {**os.environ, "LAGMEMO_ARTIFACTS": str(tmp_path), "PYTHONPATH": str(REPO)}
    r = subprocess.run([sys.executable, "-m", "pipeline", "stage=explore", "scene=tiny", override,
                        "runtime.progress=false"], cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and r.stderr.startswith("error: ") and "Traceback" not in r.stderr
    for e in expect:
        assert e in r.stderr, r.stderr
    assert not (tmp_path / "tiny").exists()  # nothing computed, no artifact folder
    assert "computing" not in r.stdout + r.stderr


@pytest.mark.parametrize("override, match", [
    ("memory.codebook.k1=32,abc", "memory.codebook.k1='abc'"),         # every sweep value is checked
    ("recon=fast,gpuu", r"recon=gpuu: .*did you mean gpu\?"),
    ("codebook.k1=3", r"did you mean memory.codebook.k1\?"),            # a key without its group
    ("++memory.codebook.k1_typo=5", "unknown config key"),
    ("memory.codebook.k1=null", "not Optional"),
    ("scene.name=../x", "not a valid name"),
    ("x=[1", "cannot parse the override"),
    ("memory/nosuch=a", "not a config group"),
])
def test_check_override_refuses(override, match):
    with pytest.raises(UserError, match=match) as e:
        check_override(override)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("override", ["memory.codebook.k1=5", "memory.codebook.k1=32,64", "scene=tiny", "recon=fast,gpu",
                                      "scene.goals.modality_weights=[1,0,0]", "scene.depth_scale=0.001",
                                      "scene.depth_scale=null", "hydra/launcher=local_parallel", "hydra.job.chdir=false",
                                      "clean.dry_run=true", "~scene.goals", "paths.artifacts=/tmp/x", "scene.name=all"])
def test_check_override_accepts_valid(override):
    check_override(override)


def test_override_args_skips_flags():
    args, multirun, info = override_args(["-m", "--config-name", "x", "scene=tiny", "--cfg=job"])
    assert args == ["scene=tiny"] and multirun and not info
    assert override_args(["--help"])[2]


@pytest.mark.parametrize("override, match", [
    ("scene.seed=-5", "scene.seed=-5 must be >= 0"),
    ("explore.seed=-1", "explore.seed=-1 must be >= 0"),
    ("scene.camera.resolution_scale=nan", "scene.camera.resolution_scale=nan is not a number"),
    ("scene.full_id=../../x", "scene.full_id='../../x' must be an HM3D id"),
])
def test_validation_before_any_stage(tmp_path, override, match):
    cfg = compose(["scene=tiny", f"paths.artifacts={tmp_path}", "runtime.progress=false", override])
    with pytest.raises(UserError, match=match) as ei:
        run_target(cfg, "score", report=lambda m: None)
    assert "\n" not in str(ei.value)
    assert not (tmp_path / "tiny").exists()


def test_camera_validator_does_not_crash_on_nan():
    from omegaconf import OmegaConf

    from pipeline.world.config import CameraConfig, validate_camera

    cam = OmegaConf.structured(CameraConfig)
    cam.resolution_scale = float("nan")
    with pytest.raises(UserError, match="cam.resolution_scale=nan must be a finite number"):
        validate_camera(cam, "cam")


def test_codebook_sizes_without_fixed_sizing_are_refused():
    from pipeline.overrides import check_overrides

    for args in (["memory.codebook.k1=32"], ["memory.codebook.k1=32,64", "scene=tiny"], ["memory.codebook.k2=5"]):
        with pytest.raises(UserError, match="memory.codebook.sizing=fixed"):
            check_overrides(args)
    # with fixed sizing, or a memory profile that sets its own, the sizes are taken
    check_overrides(["memory.codebook.sizing=fixed", "memory.codebook.k1=32"])
    check_overrides(["memory=fast", "memory.codebook.k1=8"])
    assert compose(["memory=fast"]).memory.codebook.sizing == "fixed"
    assert compose([]).memory.codebook.sizing == "auto"
