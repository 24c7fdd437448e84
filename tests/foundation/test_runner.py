"""Caching, keys, atomic writes under SIGKILL, and two-process locking, on a toy stage graph."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.runner import compute_keys, run_target
from pipeline.store import Store, file_hash, open_artifact
from tests.foundation.toy_pipeline import REGISTRY, make_cfg

HERE = Path(__file__).parent
SCRIPT = HERE / "toy_pipeline.py"
REPO = HERE.parent.parent


def _run(root, *pairs, wait=True):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, str(SCRIPT), str(root), *pairs]
    if not wait:
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout


def _lines(msgs, word):
    return [m for m in msgs if word in m]


def test_key_is_stable_and_ignores_non_semantic_keys(tmp_path):
    k1 = compute_keys(REGISTRY, make_cfg(str(tmp_path)), "c")
    k2 = compute_keys(REGISTRY, make_cfg(str(tmp_path / "elsewhere"), **{"a.device": "cuda", "b.workers": 8,
                                                                        "runtime.device": "cuda"}), "c")
    assert k1 == k2  # paths, device, workers do not matter
    assert all(len(k) == 16 and int(k, 16) >= 0 for k in k1.values())
    k3 = compute_keys(REGISTRY, make_cfg(str(tmp_path), **{"b.scale": 2.0}), "c")
    assert k3["a"] == k1["a"] and k3["b"] != k1["b"] and k3["c"] != k1["c"]  # downstream key follows upstream


def test_key_same_in_another_process(tmp_path):
    code = ("from tests.foundation.toy_pipeline import REGISTRY, make_cfg;"
            "from pipeline.runner import compute_keys;"
            f"print(compute_keys(REGISTRY, make_cfg({str(tmp_path)!r}), 'c'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO,
                         env={**os.environ, "PYTHONPATH": str(REPO), "PYTHONHASHSEED": "123"})
    assert out.stdout.strip() == str(compute_keys(REGISTRY, make_cfg(str(tmp_path)), "c"))


def test_second_run_reuses_and_param_change_recomputes_downstream_only(tmp_path):
    msgs: list[str] = []
    cfg = make_cfg(str(tmp_path))
    arts = run_target(cfg, registry=REGISTRY, report=msgs.append)
    assert len(_lines(msgs, "computing")) == 3
    assert arts["c"].table("result")["value"].tolist() == [45.0]

    msgs.clear()
    run_target(cfg, registry=REGISTRY, report=msgs.append)
    assert len(_lines(msgs, "reused")) == 3 and not _lines(msgs, "computing")

    msgs.clear()
    arts = run_target(make_cfg(str(tmp_path), **{"b.scale": 2.0}), registry=REGISTRY, report=msgs.append)
    assert [m.split("]")[0][1:] for m in _lines(msgs, "computing")] == ["b", "c"]
    assert _lines(msgs, "[a] cached")
    assert arts["c"].table("result")["value"].tolist() == [90.0]

    msgs.clear()
    run_target(make_cfg(str(tmp_path), **{"runtime.device": "cuda", "b.workers": 4}), registry=REGISTRY,
               report=msgs.append)
    assert not _lines(msgs, "computing")


def test_manifest_records_what_the_issue_asks(tmp_path):
    arts = run_target(make_cfg(str(tmp_path)), registry=REGISTRY, report=lambda m: None)
    m = arts["b"].manifest
    for k in ("key", "stage", "version", "config", "upstream", "start_time", "end_time", "wall_seconds",
              "cpu_seconds", "peak_rss_bytes", "files", "package_version", "git_commit"):
        assert k in m, k
    assert m["upstream"] == {"a": arts["a"].key}
    assert m["config"] == {"b": {"scale": 1.0, "sleep": 0.0}}  # non-semantic 'workers' dropped
    assert m["peak_rss_bytes"] > 10_000_000
    files_a = arts["a"].manifest["files"]
    assert any(f.startswith("data.zarr/") for f in files_a) and all(v["size"] > 0 for v in files_a.values())
    for rel, v in files_a.items():  # the hash recorded while writing is the hash of the bytes on disk
        assert v["size"] == (arts["a"].path / rel).stat().st_size and v["xxh3"] == file_hash(arts["a"].path / rel)
    assert "_writer.json" not in files_a and not (arts["a"].path / "_writer.json").exists()
    assert open_artifact("toy", "c", root=tmp_path).key == arts["c"].key


@pytest.mark.parametrize("delay", [0.3, 0.9, 1.6])
def test_sigkill_mid_stage_leaves_no_complete_artifact(tmp_path, delay):
    proc = _run(tmp_path, "a.sleep=2", wait=False)
    stage_dir = tmp_path / "toy" / "a"
    t0 = time.time()
    while not list(stage_dir.glob("*.tmp-*")) and time.time() - t0 < 30:
        time.sleep(0.02)
    time.sleep(delay)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    store = Store(tmp_path)
    assert store.complete("toy", "a") == []
    assert list(stage_dir.glob("*.tmp-*")), "the killed writer's tmp dir should be left as garbage"
    # `clean` removes it (the dead process holds no lock), and a rerun computes the stage
    removed = store.clean("toy")
    assert removed and not list(stage_dir.glob("*.tmp-*"))
    out = _run(tmp_path, "a.sleep=0.2")
    assert "[a] computing" in out
    (art,) = store.complete("toy", "a")
    assert art.zarr("data")["x"][:].sum() == 45


def test_rerun_after_kill_without_clean_recomputes(tmp_path):
    proc = _run(tmp_path, "a.sleep=2", wait=False)
    stage_dir = tmp_path / "toy" / "a"
    while not list(stage_dir.glob("*.tmp-*")):
        time.sleep(0.02)
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    out = _run(tmp_path, "a.sleep=2")  # same key as the killed run
    assert "[a] computing" in out and "[c] done" in out
    assert not list(stage_dir.glob("*.tmp-*"))  # the writer removed the dead tmp dir of its key


def test_two_processes_compute_each_stage_once(tmp_path):
    procs = [_run(tmp_path, "a.sleep=1.5", "b.sleep=0.5", wait=False) for _ in range(2)]
    outs = [p.communicate(timeout=120)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs)
    lines = "".join(outs).splitlines()
    for stage in "abc":
        assert len([m for m in lines if m.startswith(f"[{stage}] computing")]) == 1, lines
        assert len([m for m in lines if m.startswith(f"[{stage}]") and "reused" in m]) == 1, lines
    assert any("being computed by another process" in m for m in lines)
    assert len(Store(tmp_path).complete("toy", "c")) == 1


def test_clean_keeps_tmp_dir_of_live_writer(tmp_path):
    proc = _run(tmp_path, "a.sleep=2", wait=False)
    stage_dir = tmp_path / "toy" / "a"
    while not list(stage_dir.glob("*.tmp-*")):
        time.sleep(0.02)
    assert Store(tmp_path).clean("toy") == []
    assert list(stage_dir.glob("*.tmp-*"))
    proc.communicate(timeout=60)
    assert proc.returncode == 0


def test_clean_unreferenced(tmp_path):
    run_target(make_cfg(str(tmp_path)), registry=REGISTRY, report=lambda m: None)
    arts = run_target(make_cfg(str(tmp_path), **{"c.offset": 1.0}), registry=REGISTRY, report=lambda m: None)
    store = Store(tmp_path)
    assert len(store.complete("toy", "c")) == 2
    removed = store.clean("toy", unreferenced=True)
    assert len(removed) == 1 and [a.key for a in store.complete("toy", "c")] == [arts["c"].key]


def test_truncated_artifact_is_a_clear_error(tmp_path):
    from pipeline.errors import UserError

    arts = run_target(make_cfg(str(tmp_path)), registry=REGISTRY, report=lambda m: None)
    (arts["c"].path / "result.parquet").write_bytes(b"PAR1garbage")
    with pytest.raises(UserError, match="result.parquet: content differs from the manifest"):
        arts["c"].table("result")  # hashed on read whatever its size
    (arts["a"].path / "manifest.json").write_text("{trunc")
    assert Store(tmp_path).get("toy", "a", arts["a"].key) is None  # moved aside, so the runner recomputes it
    assert [p.name.split(".corrupt-")[0] for p in (tmp_path / "toy" / "a").glob("*.corrupt-*")] == [arts["a"].key]


def test_ignored_keys_do_not_enter_the_key(tmp_path):
    from pipeline.runner import Stage, StageSpec, compute_key

    spec = StageSpec("a", 1, (), ("a",), ignore=("a.sleep",))
    base = compute_key(spec, make_cfg(str(tmp_path)), {})
    assert compute_key(spec, make_cfg(str(tmp_path), **{"a.sleep": 5.0}), {}) == base
    assert compute_key(spec, make_cfg(str(tmp_path), **{"a.n": 11}), {}) != base
