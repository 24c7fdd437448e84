"""Slow checks (``make test-slow``): multirun through the submitit_local launcher, and the notebook."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def _env(root):
    return {**os.environ, "LAGMEMO_ARTIFACTS": str(root), "PYTHONPATH": str(REPO)}


def test_multirun_submitit_local_shares_upstream(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pipeline", "-m", "scene=tiny", "stage=goals",
                        "scene.seed=0,1", "hydra/launcher=submitit_local", "runtime.progress=false"],
                       cwd=REPO, env=_env(tmp_path), capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    results = sorted(tmp_path.glob("_hydra/sweeps/*/*/*/result.json"))
    assert len(results) == 2
    keys = [json.loads(p.read_text())["keys"]["goals"] for p in results]
    assert keys[0] != keys[1]
    assert list(tmp_path.glob("_hydra/sweeps/*/*/sweep_summary.parquet"))


def test_notebook_executes(tmp_path):
    import nbformat
    from nbclient import NotebookClient

    r = subprocess.run([sys.executable, "-m", "pipeline", "stage=score", "scene=tiny", "recon=fast", "memory=fast",
                        "runtime.progress=false"], cwd=REPO, env=_env(tmp_path), capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    nb = nbformat.read(REPO / "notebooks" / "inspect_artifacts.ipynb", as_version=4)
    os.environ.update({"LAGMEMO_ARTIFACTS": str(tmp_path), "SCENE": "tiny"})
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(REPO)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    assert any("codebook entries" in "".join(o.get("text", "")) for o in outputs)
