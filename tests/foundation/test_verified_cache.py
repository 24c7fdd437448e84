"""Verified reads, damaged artifacts, one-line failures, read-only stores and status, on the toy graph."""

from __future__ import annotations

import errno
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.errors import StageError, UserError
from pipeline.runner import Stage, StageSpec, compute_keys, fingerprint, run_target, status
from pipeline.store import REQUIRED_FIELDS, ArtifactWriter, Store
from tests.foundation.readonly import read_only_root
from tests.foundation.toy_pipeline import REGISTRY, make_cfg


def _run(root, msgs=None, registry=REGISTRY, **over):
    return run_target(make_cfg(str(root), **over), registry=registry,
                      report=(msgs.append if msgs is not None else lambda m: None))


def _corrupt_dirs(root, stage):
    return sorted((Path(root) / "toy" / stage).glob("*.corrupt-*"))


def _chunk(art) -> Path:
    (c,) = [p for p in (art.path / "data.zarr" / "x" / "c").rglob("*") if p.is_file()]
    return c


@pytest.fixture
def cached(tmp_path):
    arts = _run(tmp_path, **{"a.n": 5000})  # 20 kB of float32: one chunk
    return tmp_path, arts


def _rerun_recomputes(root, arts, stage):
    """Rerun the toy graph: ``stage`` is moved aside and recomputed, the result equals the original."""
    msgs: list[str] = []
    again = _run(root, msgs, **{"a.n": 5000})
    assert [m for m in msgs if "computing" in m] == [f"[{stage}] computing {arts[stage].key}"]
    assert len(_corrupt_dirs(root, stage)) == 1
    assert again["c"].table("result")["value"][0] == arts["c"].table("result")["value"][0]
    assert again[stage].problem("full") is None
    return again


def test_deleted_chunk_is_moved_aside_and_recomputed(cached):
    root, arts = cached
    _chunk(arts["a"]).unlink()
    assert "missing" in arts["a"].problem()
    _rerun_recomputes(root, arts, "a")


def test_damaged_chunk_fails_its_hash(cached):
    root, arts = cached
    c = _chunk(arts["a"])
    b = bytearray(c.read_bytes())
    b[len(b) // 2] ^= 0xFF  # same size, different bytes
    c.write_bytes(bytes(b))
    assert "hash" in arts["a"].problem()
    _rerun_recomputes(root, arts, "a")


def test_damaged_large_chunk_fails_crc_on_read_and_is_recomputed(cached):
    """verify_small_bytes=0: no hash is checked before use; the crc32c codec catches it while b reads,
    the runner then verifies b's inputs fully, moves ``a`` aside, recomputes it and retries b."""
    root, arts = cached
    shutil.rmtree(arts["b"].path)  # b must run and read a's chunk
    c = _chunk(arts["a"])
    b = bytearray(c.read_bytes())
    b[len(b) // 2] ^= 0xFF
    c.write_bytes(bytes(b))
    assert arts["a"].problem("small", small_bytes=0) is None  # sizes agree
    msgs: list[str] = []
    again = _run(root, msgs, **{"a.n": 5000, "runtime.verify_small_bytes": 0})
    assert any("damaged input (a)" in m for m in msgs), msgs
    assert [m.split()[0] for m in msgs if m.startswith("[") and "computing" in m] == ["[b]", "[a]", "[b]"]
    assert len(_corrupt_dirs(root, "a")) == 1
    assert again["b"].attrs["sum"] == float(np.arange(5000, dtype=np.float32).sum())


def test_truncated_table_is_recomputed(cached):
    root, arts = cached
    p = arts["c"].path / "result.parquet"
    p.write_bytes(p.read_bytes()[:-10])
    assert "bytes, the manifest says" in arts["c"].problem()
    _rerun_recomputes(root, arts, "c")


@pytest.mark.parametrize("damage", ["empty", "missing_files", "old_layout", "garbage", "deleted_zarr_json"])
def test_bad_manifest_or_metadata_is_incomplete(cached, damage):
    root, arts = cached
    a = arts["a"]
    mpath = a.path / "manifest.json"
    m = json.loads(mpath.read_text())
    if damage == "empty":
        mpath.write_text("{}")
    elif damage == "missing_files":
        del m["files"]
        mpath.write_text(json.dumps(m))
    elif damage == "old_layout":  # the manifest of the previous version: sizes only
        m["files"] = {k: v["size"] for k, v in m["files"].items()}
        del m["manifest_version"]
        mpath.write_text(json.dumps(m))
    elif damage == "garbage":
        mpath.write_text("{trunc")
    else:
        (a.path / "data.zarr" / "x" / "zarr.json").unlink()
    assert Store(root).get("toy", "a", a.key) is None
    msgs: list[str] = []
    again = _run(root, msgs, **{"a.n": 5000})
    assert [m for m in msgs if "computing" in m] == [f"[a] computing {a.key}"]
    assert again["a"].problem("full") is None and len(_corrupt_dirs(root, "a")) == 1


def test_required_fields_are_what_get_checks(cached):
    root, arts = cached
    m = arts["b"].manifest
    assert all(f in m for f in REQUIRED_FIELDS)
    for f in REQUIRED_FIELDS:
        bad = {k: v for k, v in m.items() if k != f}
        (arts["b"].path / "manifest.json").write_text(json.dumps(bad))
        assert f in arts["b"].__class__(arts["b"].path).problem()


def test_verify_modes(cached):
    """small: hashes only files up to the threshold; full: all; an unknown mode is a UserError."""
    root, arts = cached
    c = _chunk(arts["a"])
    b = bytearray(c.read_bytes())
    b[0] ^= 0xFF
    c.write_bytes(bytes(b))
    size = c.stat().st_size
    assert arts["a"].problem("small", small_bytes=size - 1) is None
    assert "hash" in arts["a"].problem("small", small_bytes=size)
    assert "hash" in arts["a"].problem("full", small_bytes=0)
    with pytest.raises(UserError, match="runtime.verify"):
        Store(root, verify="sometimes")


def test_status_lists_damaged_leftover_and_in_progress(cached):
    root, arts = cached
    store = Store(root)
    _chunk(arts["a"]).unlink()
    leftover = root / "toy" / "b" / f"{arts['b'].key}.tmp-deadbeef0000"
    leftover.mkdir()
    (leftover / "part.bin").write_bytes(b"x" * 100)
    lock = store.lock("toy", "c", "f" * 16)
    lock.acquire()
    try:
        writer = store.begin("toy", "c", "f" * 16)
        rows, left = status(make_cfg(str(root), **{"a.n": 5000}), registry=REGISTRY)
        assert [r["cached"] for r in rows] == ["damaged", True, True]  # a is damaged ...
        assert "missing" in rows[0]["problem"] and arts["a"].path.is_dir()  # ... and status left it in place
        kinds = {r["kind"]: r for r in left}
        assert set(kinds) == {"tmp", "writing"}
        assert kinds["tmp"]["path"] == leftover and kinds["tmp"]["size_bytes"] == 100
        w = kinds["writing"]
        assert w["path"] == writer.path and w["pid"] > 0 and w["host"] and w["start_time"]
        removed = store.clean("toy")
        assert set(removed) == {leftover, arts["a"].path}  # clean verifies; the live writer is left alone
        assert writer.path.is_dir()
    finally:
        lock.release()


def test_failed_stage_is_one_line_and_removes_its_tmp_dir(tmp_path, monkeypatch):
    """A full disk inside a stage: StageError naming the stage, the file and the cause; no tmp dir."""
    def full_disk(self, name, table):
        raise OSError(errno.ENOSPC, "No space left on device", str(self.path / f"{name}.parquet"))

    monkeypatch.setattr(ArtifactWriter, "write_table", full_disk)
    with pytest.raises(StageError) as ei:
        _run(tmp_path)
    msg = str(ei.value)
    assert msg.startswith("stage c: OSError: No space left on device (") and "result.parquet" in msg
    assert "\n" not in msg
    assert not list((tmp_path / "toy" / "c").glob("*.tmp-*"))
    assert (tmp_path / "toy" / "b").is_dir() and Store(tmp_path).complete("toy", "b")  # upstream kept


def test_bug_in_a_stage_is_a_stage_error(tmp_path):
    def broken(ctx):
        ctx.out.write_arrays("half", {"x": np.zeros(3)})
        return {"x": 1 / 0}

    reg = {**REGISTRY, "b": Stage(REGISTRY["b"].spec, broken)}
    with pytest.raises(StageError, match=r"^stage b: ZeroDivisionError: division by zero at test_verified_cache.py:\d+$"):
        _run(tmp_path, registry=reg)
    assert not list((tmp_path / "toy" / "b").iterdir()) or \
        all(p.suffix == ".lock" for p in (tmp_path / "toy" / "b").iterdir())


def test_failed_commit_removes_its_tmp_dir(tmp_path, monkeypatch):
    import pipeline.store as store_mod

    real = store_mod.json.dump

    def dump(obj, fh, **kw):
        if isinstance(obj, dict) and "files" in obj:
            raise OSError(errno.ENOSPC, "No space left on device", fh.name)
        return real(obj, fh, **kw)

    monkeypatch.setattr(store_mod.json, "dump", dump)
    with pytest.raises(StageError, match="stage a: OSError: No space left on device .*manifest.json"):
        _run(tmp_path)
    assert not list((tmp_path / "toy" / "a").glob("*.tmp-*"))


def test_read_only_store_serves_a_cached_run(cached, monkeypatch, caplog):
    """Every write under the root fails (EROFS): a fully cached run still returns its artifacts and
    warns that latest.json was not updated; a run that needs to compute fails in one line."""
    root, arts = cached
    read_only_root(monkeypatch, root)
    before = (root / "toy" / "latest.json").read_text()
    with caplog.at_level("WARNING"):
        again = _run(root, **{"a.n": 5000})
    assert {n: a.key for n, a in again.items()} == {n: a.key for n, a in arts.items()}
    assert any("latest.json" in r.getMessage() for r in caplog.records)
    assert (root / "toy" / "latest.json").read_text() == before
    with pytest.raises(StageError, match="stage c: OSError: Read-only file system"):
        _run(root, **{"a.n": 5000, "c.offset": 2.0})


def test_hydra_run_dir_is_unique_per_process_and_falls_back_when_read_only(tmp_path, monkeypatch):
    import os
    import subprocess
    import sys

    from pipeline.config import hydra_dir

    code = "from pipeline.config import hydra_dir; print(hydra_dir(%r))" % str(tmp_path)
    outs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           cwd=Path(__file__).parents[2]).stdout.strip() for _ in range(2)]
    assert outs[0] != outs[1] and all(o.startswith(str(tmp_path / "_hydra" / "runs")) for o in outs)
    assert outs[0].endswith(f"-{outs[0].rsplit('-', 1)[1]}") and hydra_dir(str(tmp_path)) == hydra_dir(str(tmp_path))
    monkeypatch.setattr(os, "access", lambda p, m: False)
    assert not hydra_dir(str(tmp_path)).startswith(str(tmp_path))


# ----------------------------------------------------------------------------- fingerprints


def _stage_with_files(files):
    def run_x(ctx):
        ctx.out.attrs["n"] = len(files)
        return {}

    return {"x": Stage(StageSpec("x", 1, (), ("a",)), run_x, external_files=lambda cfg: list(files))}


def test_external_files_enter_the_key(tmp_path):
    rec = tmp_path / "rec"
    rec.mkdir()
    (rec / "local_pos.txt").write_text("0 1 0 0 0 0 0 0\n1 1 0 0 0 0 0 0\n")
    (rec / "big.bin").write_bytes(b"\0" * 300_000)  # above the content-hash size: size + mtime only
    cfg = make_cfg(str(tmp_path / "art"))
    reg = _stage_with_files([rec])
    k0 = compute_keys(reg, cfg, "x")["x"]
    assert compute_keys(reg, cfg, "x")["x"] == k0
    st0 = (rec / "local_pos.txt").stat()
    (rec / "local_pos.txt").write_text("0 1 0 0 0 0 0 0\n1 1 0 0 0 0 0 9\n")  # same size, new content
    os_utime(rec / "local_pos.txt", st0)  # ... and the same mtime: only the content hash sees it
    k1 = compute_keys(reg, cfg, "x")["x"]
    assert k1 != k0
    st1 = (rec / "big.bin").stat()
    os_utime(rec / "big.bin", st1, shift_ns=1_000_000_000)
    assert compute_keys(reg, cfg, "x")["x"] not in (k0, k1)
    fp = fingerprint([rec], 262144)
    assert [Path(r["path"]).name for r in fp] == ["big.bin", "local_pos.txt"]
    assert "xxh3" not in fp[0] and "xxh3" in fp[1]
    # a stage without external files keeps its old key layout (procedural scenes are unaffected)
    assert compute_keys(_stage_with_files([]), cfg, "x")["x"] == compute_keys(
        {"x": Stage(StageSpec("x", 1, (), ("a",)), lambda c: {})}, cfg, "x")["x"]


def os_utime(path, st, shift_ns=0):
    import os

    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + shift_ns))


@settings(max_examples=25, deadline=None)
@given(st.binary(min_size=1, max_size=64), st.integers(0, 63), st.integers(1, 255))
def test_fingerprint_sees_every_one_byte_change(tmp_path_factory, data, pos, flip):
    d = tmp_path_factory.mktemp("fp")
    f = d / "q.txt"
    f.write_bytes(data)
    st0 = f.stat()
    fp0 = fingerprint([d], 1024)
    b = bytearray(data)
    b[pos % len(b)] ^= flip
    f.write_bytes(bytes(b))
    os_utime(f, st0)
    assert fingerprint([d], 1024) != fp0


def test_stage_results_are_deterministic_under_the_runner(tmp_path):
    """The CPU backward of advanced indexing (index_put_ with accumulate) sums in a thread-timing
    order unless torch's deterministic algorithms are on; the runner turns them on for every stage."""
    import torch

    def grad_stage(ctx):
        g = torch.Generator().manual_seed(0)
        idx = torch.randint(0, 1000, (1_000_000,), generator=g)
        w = torch.randn(1_000_000, 1, generator=g)
        f = torch.randn(1000, 6, generator=g).requires_grad_()
        (f[idx] * w).sum().backward()
        ctx.out.write_arrays("grad", {"g": f.grad.numpy()})
        return {}

    reg = {"a": Stage(StageSpec("a", 1, (), ("a",)), grad_stage)}
    torch.set_num_threads(max(2, torch.get_num_threads()))
    runs = [run_target(make_cfg(str(tmp_path / str(i)), stage="a"), registry=reg, report=lambda m: None)["a"]
            for i in range(3)]
    grads = [r.zarr("grad")["g"][:].tobytes() for r in runs]
    assert grads[0] == grads[1] == grads[2]


def test_damaged_large_table_fails_its_page_crc_and_is_recomputed(tmp_path):
    """A table above verify_small_bytes is not hashed before use; its parquet page CRCs catch a flipped
    byte when the downstream stage reads it, and the runner recomputes the table's artifact."""
    import pandas as pd

    def write(ctx):
        ctx.out.write_table("t", pd.DataFrame({"x": np.random.default_rng(0).normal(size=300_000)}))  # 2.4 MB
        return {}

    def read(ctx):
        ctx.out.attrs["sum"] = float(ctx.inputs["a"].table("t")["x"].sum())
        return {}

    reg = {"a": Stage(StageSpec("a", 1, (), ("a",)), write), "b": Stage(StageSpec("b", 1, ("a",), ("b",)), read)}
    cfg = make_cfg(str(tmp_path), stage="b")
    arts = run_target(cfg, registry=reg, report=lambda m: None)
    p = arts["a"].path / "t.parquet"
    assert p.stat().st_size > (1 << 20)
    shutil.rmtree(arts["b"].path)
    b = bytearray(p.read_bytes())
    b[len(b) // 2] ^= 0xFF
    p.write_bytes(bytes(b))
    msgs: list[str] = []
    again = run_target(cfg, registry=reg, report=msgs.append)
    assert any("damaged input (a)" in m for m in msgs), msgs
    assert again["b"].attrs["sum"] == arts["b"].attrs["sum"] and len(_corrupt_dirs(tmp_path, "a")) == 1
