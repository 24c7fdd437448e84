"""Viewer pieces that need neither artifacts nor a browser: config checks, missing artifacts, picking, colours."""

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from omegaconf import OmegaConf

from pipeline.errors import UserError
from pipeline.runner import compose
from pipeline.viewer.app import Viewer, palette
from pipeline.viewer.browser import changed_fraction, distinct_colours
from pipeline.viewer.config import ViewConfig, validate_view
from pipeline.viewer.data import make_command, resolve_artifacts

ROOT = Path(__file__).resolve().parents[2]


def test_missing_artifacts_name_the_command(tmp_path):
    cfg = compose(["scene=tiny", "memory=fast", f"paths.artifacts={tmp_path}"])
    with pytest.raises(UserError, match=r"no cached artifact for explore .*make localize SCENE=tiny ARGS='memory=fast paths"):
        resolve_artifacts(cfg, ["scene=tiny", "memory=fast", f"paths.artifacts={tmp_path}"])


def test_cli_missing_artifacts_exit_2_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pipeline", "view", "scene=tiny", f"paths.artifacts={tmp_path}"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    err = [line for line in r.stderr.splitlines() if line.startswith("error:")]
    assert len(err) == 1 and "make localize SCENE=tiny" in err[0]


def test_make_command_keeps_semantic_overrides_only():
    cfg = OmegaConf.create({"scene": {"name": "demo"}})
    assert make_command(cfg, ["scene=demo", "view.port=9000", "recon=fast"]) == "make localize SCENE=demo ARGS=recon=fast"
    assert make_command(cfg, []) == "make localize SCENE=demo"


def test_view_exposure_only_when_asked():
    validate_view(OmegaConf.structured(ViewConfig()))
    with pytest.raises(UserError, match="share=true"):
        validate_view(OmegaConf.structured(ViewConfig(host="0.0.0.0")))
    validate_view(OmegaConf.structured(ViewConfig(host="0.0.0.0", share=True)))
    with pytest.raises(UserError, match="view.port"):
        validate_view(OmegaConf.structured(ViewConfig(port=70000)))
    assert ViewConfig().host == "127.0.0.1" and not ViewConfig().share


def test_nearest_entry_to_a_ray():
    # three entries; a ray along +x at height 1 passes through the second, behind the origin lies the third
    entries = pd.DataFrame({"x": [0.0, 2.0, -3.0], "y": [5.0, 1.05, 1.0], "z": [0.0, 0.0, 0.0]})
    v = Viewer.__new__(Viewer)
    v.data = SimpleNamespace(entries=entries)
    assert v.nearest_entry(np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])) == 1
    assert v.nearest_entry(np.array([0.0, 1.0, 0.0]), np.array([-2.0, 0.0, 0.0])) == 2


def test_cluster_colours_are_distinct_and_browser_metrics():
    p = (palette(32) * 255).astype(int)
    assert len({tuple(c) for c in p}) == 32
    img = np.zeros((10, 10, 3), np.uint8)
    assert distinct_colours(img) == 1
    img2 = img.copy()
    img2[:5] = 255
    assert distinct_colours(img2) == 2
    assert changed_fraction(img, img2) == pytest.approx(0.5)
    assert changed_fraction(img, img) == 0.0
