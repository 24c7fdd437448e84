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


FAST = ["scene=tiny", "explore=fast", "perception=fast", "recon=fast", "memory=fast", "baseline=fast"]


def test_cluster_path_two_jobs_share_upstream_once(tmp_path):
    """The submitit code path (hydra/launcher=cluster_local: submitit's local executor, real
    processes, pickled task and config) runs a 2-job query sweep on one artifact root; the jobs run at the
    same time, every shared upstream stage is computed exactly once (the per-key locks: the other job
    waits and reuses it), the query stages once per job, and the sweep summary is written."""
    r = subprocess.run([sys.executable, "-m", "pipeline", "-m", *FAST, "localize.lagmemo.nms_radius=0.0,1.0",
                        "hydra/launcher=cluster_local", "runtime.progress=false", "runtime.torch_threads=1"],
                       cwd=REPO, env=_env(tmp_path), capture_output=True, text=True, timeout=1500)
    assert r.returncode == 0, r.stderr[-3000:]
    sweeps = [p.parent for p in tmp_path.glob("_hydra/sweeps/*/*/sweep_summary.parquet")]
    assert len(sweeps) == 1
    sweep = sweeps[0]
    import pandas as pd

    summary = pd.read_parquet(sweep / "sweep_summary.parquet")
    assert sorted(summary["overrides"].str.extract(r"nms_radius=([0-9.]+)")[0]) == ["0.0", "1.0"]
    assert summary.filter(like="lagmemo/").notna().all().all() and len(summary) == 2
    results = [json.loads(p.read_text()) for p in sorted(sweep.glob("*/result.json"))]
    assert len(results) == 2
    shared = ["explore", "goals", "perceive", "reconstruct", "memory", "vlmaps"]
    for n in shared:
        assert results[0]["keys"][n] == results[1]["keys"][n], n
        assert len(list(tmp_path.glob(f"tiny/{n}/*/manifest.json"))) == 1, n
    for n in ("localize", "score"):
        assert results[0]["keys"][n] != results[1]["keys"][n]
        assert len(list(tmp_path.glob(f"tiny/{n}/*/manifest.json"))) == 2, n
    # the report lines of both jobs (submitit's per-job logs): each shared stage computed once in all
    logs = "".join(p.read_text(errors="replace") for p in (sweep / ".submitit").rglob("*") if p.is_file()
                   and p.suffix in (".out", ".err"))
    for n in shared:
        assert logs.count(f"[{n}] computing ") == 1, (n, logs[-3000:])
    for n in ("localize", "score"):
        assert logs.count(f"[{n}] computing ") == 2, n
    # both jobs ran in their own processes, at the same time (the second waited on a lock or reused)
    assert "being computed by another process" in logs or "computed by another process" in logs or \
        logs.count("cached") >= len(shared)
    m = json.loads(next(tmp_path.glob("tiny/memory/*/manifest.json")).read_text())
    assert m["numerics"]["env"].get("NUMBA_CPU_NAME", "x86-64-v3") == "x86-64-v3"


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
