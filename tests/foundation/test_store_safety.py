"""The store never writes or deletes outside its root and never serves a file it did not write.

Traversal and ``clean`` first, then unlisted files, non-object manifests, read-only ``status`` and
checksums of large files read through the Artifact API.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import UserError
from pipeline.runner import Stage, StageSpec, run_target, status
from pipeline.store import Artifact, DamagedArtifact, Store
from tests.foundation.readonly import read_only_root
from tests.foundation.toy_pipeline import REGISTRY, make_cfg

REPO = Path(__file__).resolve().parents[2]


def cli(*args, root, timeout=300):
    env = {**os.environ, "LAGMEMO_ARTIFACTS": str(root), "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "pipeline", *args, "runtime.progress=false"], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout)


def tree(base: Path) -> set[str]:
    return {p.relative_to(base).as_posix() for p in base.rglob("*")}


def _run(root, msgs=None, registry=REGISTRY, **over):
    return run_target(make_cfg(str(root), **over), registry=registry,
                      report=(msgs.append if msgs is not None else lambda m: None))


# ------------------------------------------------------------------ 1. traversal


@pytest.fixture
def nested(tmp_path):
    """root = <tmp>/a/b/root, with a foreign folder beside it and old Hydra logs inside it."""
    root = tmp_path / "a" / "b" / "root"
    (root / "_hydra" / "runs" / "old").mkdir(parents=True)
    (root / "_hydra" / "runs" / "old" / "cli.log").write_text("log")
    (tmp_path / "a" / "keep").mkdir()
    (tmp_path / "a" / "keep" / "data.txt").write_text("precious")
    return tmp_path, root


@pytest.mark.parametrize("args", [
    ["stage=explore", "scene=tiny", "scene.name=../../x"],
    ["stage=explore", "scene=tiny", "scene.name=.."],
    ["stage=explore", "scene=tiny", "scene.name=/tmp/lagmemo-abs-x"],
    ["clean", "scene.name=.."],
    ["clean", "scene.name=../../keep"],
    ["status", "scene=tiny", "scene.name=../x"],
])
def test_cli_traversal_is_refused_in_one_line(nested, args):
    tmp, root = nested
    before = tree(tmp)
    r = cli(*args, root=root)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "scene.name=" in r.stderr and "not a valid name" in r.stderr
    assert tree(tmp) == before  # nothing written or removed, inside the root or outside it
    assert not Path("/tmp/lagmemo-abs-x").exists()


@pytest.mark.parametrize("name", ["..", "../x", "../../x", "/abs/x", ".", "a/b", "", " x", "_hydra", ".hidden", "x" * 129])
def test_store_refuses_unsafe_scene_names(tmp_path, name):
    root = tmp_path / "root"
    with pytest.raises(UserError, match="not a valid name") as e:
        _run(root, **{"scene.name": name})
    assert "\n" not in str(e.value)
    assert not (tmp_path / "x").exists() and (not root.exists() or not any(root.iterdir()))
    store = Store(root)
    for call in (lambda: store.stage_dir(name, "a"), lambda: store.clean(name), lambda: store.leftovers(name),
                 lambda: store.read_latest(name)):
        with pytest.raises(UserError, match="not a valid name"):
            call()


def test_store_refuses_unsafe_stage_and_key_names_and_symlinks_out(tmp_path):
    root = tmp_path / "root"
    store = Store(root)
    for stage, key in (("..", "0" * 16), ("a", "../../x"), ("a", "/abs"), ("a/b", "0" * 16)):
        with pytest.raises(UserError, match="not a valid name"):
            store.begin("toy", stage, key)
    outside = tmp_path / "outside"
    outside.mkdir()
    root.mkdir()
    (root / "toy").symlink_to(outside, target_is_directory=True)
    with pytest.raises(UserError, match="outside"):
        _run(root)
    assert not any(outside.iterdir())
    assert store.clean() == [] and store.leftovers() == []  # a symlinked scene folder is never walked


def test_artifact_file_names_stay_inside_the_artifact(tmp_path):
    arts = _run(tmp_path)
    with pytest.raises(UserError, match="outside"):
        arts["a"].file("../../../latest.json")
    w = Store(tmp_path).begin("toy", "a", "0" * 16)
    with pytest.raises(UserError, match="outside"):
        w.file("../escape.txt")


# ------------------------------------------------------------------ 1. clean only removes the store's own names

KEY = "0123456789abcdef"


@pytest.fixture
def messy(tmp_path):
    """A toy store with foreign files and folders next to the store's own leftovers."""
    root = tmp_path / "root"
    arts = _run(root)
    foreign = [root / "_hydra" / "runs" / "x" / "cli.log", root / "toy" / "a" / "notes" / "n.txt",
               root / "toy" / "a" / f"{KEY}.bak" / "f", root / "toy" / "a" / f"{KEY}.tmp-zz" / "f",
               root / "toy" / "a" / "ABCDEF0123456789" / "f", root / "toy" / "mine" / "sub" / "f",
               root / ".git" / "objects" / "f", root / "README" / "f", root / "toy" / "README.txt"]
    for f in foreign:
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("foreign")
    own = [root / "toy" / "a" / f"{KEY}.tmp-0123456789ab", root / "toy" / "b" / f"{KEY}.corrupt-20260101T000000.000000Z",
           root / "toy" / "c" / KEY, root / "toy" / "c" / "fedcba9876543210"]
    for d in own:
        d.mkdir(parents=True)
        (d / "part.bin").write_bytes(b"x" * 10)
    (own[3] / "manifest.json").write_text("null")  # a manifest that is valid JSON but not an object
    return root, arts, foreign, own


def test_clean_removes_only_what_the_store_made(messy):
    root, arts, foreign, own = messy
    store = Store(root)
    listed: list[dict] = []
    dry = store.clean("toy", dry_run=True, report=listed.append)
    assert set(dry) == set(own) and [r["path"] for r in listed] == dry
    assert all(d.is_dir() for d in own)  # the dry run removed nothing
    seen: list[Path] = []
    removed = store.clean(None, report=lambda r: seen.append(r["path"]) or (r["path"].is_dir() or pytest.fail()))
    assert set(removed) == set(own) == set(seen)  # each one reported while it still existed
    assert not any(d.exists() for d in own)
    assert all(f.read_text() == "foreign" for f in foreign)
    assert all(a.path.is_dir() and a.problem() is None for a in arts.values())
    store.clean(None, unreferenced=True)
    assert all(f.read_text() == "foreign" for f in foreign)


def test_cli_clean_dry_run_lists_then_clean_removes(messy):
    root, arts, foreign, own = messy
    r = cli("clean", "scene.name=toy", "clean.dry_run=true", root=root)
    assert r.returncode == 0, r.stderr
    assert sum(ln.startswith("would remove") for ln in r.stdout.splitlines()) == len(own)
    assert "4 directories would be removed" in r.stdout and all(d.is_dir() for d in own)
    r = cli("clean", "scene.name=toy", root=root)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert sum(ln.startswith("removing") for ln in lines) == len(own) and lines[-1] == "4 directories removed"
    assert not any(d.exists() for d in own) and all(f.read_text() == "foreign" for f in foreign)
    assert (root / "_hydra" / "runs" / "x" / "cli.log").is_file()


# ------------------------------------------------------------------ 2. files the manifest does not list


def _sparse(ctx):
    x = np.zeros(1000, np.float32)
    x[:100] = 1.0  # chunks 1..9 equal the fill value: zarr writes no file for them
    ctx.out.write_arrays("data", {"x": x}, chunks={"x": (100,)})
    return {}


def _sum(ctx):
    ctx.out.attrs["sum"] = float(ctx.inputs["a"].zarr("data")["x"][:].sum())
    return {}


SPARSE = {"a": Stage(StageSpec("a", 1, (), ("a",)), _sparse), "b": Stage(StageSpec("b", 1, ("a",), ("b",)), _sum)}


@pytest.mark.parametrize("verify", ["small", "full"])
def test_planted_chunk_is_damage(tmp_path, caplog, verify):
    arts = _run(tmp_path, registry=SPARSE, stage="b", **{"runtime.verify": verify})
    cdir = arts["a"].path / "data.zarr" / "x" / "c"
    assert sorted(p.name for p in cdir.iterdir()) == ["0"]
    shutil.copy(cdir / "0", cdir / "5")  # a valid chunk (its crc32c is right) where a fill value belongs
    import zarr

    assert float(zarr.open_group(str(arts["a"].path / "data.zarr"), mode="r")["x"][:].sum()) == 200.0  # zarr serves it
    assert "a file the manifest does not list" in arts["a"].problem(verify)
    shutil.rmtree(arts["b"].path)
    msgs: list[str] = []
    with caplog.at_level(logging.WARNING, logger="pipeline.store"):
        again = _run(tmp_path, msgs, registry=SPARSE, stage="b", **{"runtime.verify": verify})
    assert [m.split()[0] for m in msgs if "computing" in m] == ["[a]", "[b]"]
    assert again["b"].attrs["sum"] == 100.0
    lines = [r.getMessage() for r in caplog.records if "moved aside" in r.getMessage()]
    assert len(lines) == 1 and "c/5: a file the manifest does not list" in lines[0]


def test_stray_file_or_symlink_is_damage(tmp_path):
    arts = _run(tmp_path)
    (arts["c"].path / "extra.txt").write_text("x")
    assert "extra.txt: a file the manifest does not list" in arts["c"].problem()
    (arts["c"].path / "extra.txt").unlink()
    (arts["c"].path / "link").symlink_to(tmp_path, target_is_directory=True)
    assert "link: a symlink" in arts["c"].problem()


# ------------------------------------------------------------------ 3. manifests that are JSON but not objects


@pytest.mark.parametrize("text", ["null", "[]", "[1, 2]", "3", '"manifest"', "true"])
def test_non_object_manifest_is_unreadable(tmp_path, text):
    arts = _run(tmp_path)
    a = arts["a"]
    (a.path / "manifest.json").write_text(text)
    with pytest.raises(UserError, match="unreadable") as e:
        Artifact(a.path)
    assert "\n" not in str(e.value)
    store = Store(tmp_path)
    rows, _ = status(make_cfg(str(tmp_path)), registry=REGISTRY)
    assert rows[0]["cached"] == "damaged" and a.path.is_dir()  # shown, not moved
    assert store.complete("toy", "a") == []
    (left,) = store.leftovers("toy")
    assert left["kind"] == "damaged" and left["path"] == a.path
    assert store.clean("toy", dry_run=True) == [a.path]
    msgs: list[str] = []
    again = _run(tmp_path, msgs)
    assert [m for m in msgs if "computing" in m] == [f"[a] computing {a.key}"]
    assert again["a"].problem("full") is None and len(list((tmp_path / "toy" / "a").glob("*.corrupt-*"))) == 1
    corrupt = list((tmp_path / "toy" / "a").glob("*.corrupt-*"))
    assert store.clean("toy") == corrupt
    assert not list((tmp_path / "toy" / "a").glob("*.corrupt-*"))


def test_latest_json_that_is_not_an_object(tmp_path):
    _run(tmp_path)
    (tmp_path / "toy" / "latest.json").write_text("[1]")
    assert Store(tmp_path).read_latest("toy") == {}


# ------------------------------------------------------------------ 6. status changes nothing; checksums of large files


@pytest.mark.parametrize("read_only", [False, True])
def test_status_shows_damaged_and_changes_nothing(tmp_path, monkeypatch, capsys, read_only):
    from pipeline.cli import _print_status

    arts = _run(tmp_path, **{"a.n": 5000})
    (chunk,) = [p for p in (arts["a"].path / "data.zarr" / "x" / "c").rglob("*") if p.is_file()]
    chunk.unlink()
    tmpdir = tmp_path / "toy" / "b" / f"{arts['b'].key}.tmp-0123456789ab"  # a killed run's leftover, no lock file
    tmpdir.mkdir()
    (tmp_path / "toy" / "b" / f"{arts['b'].key}.lock").unlink(missing_ok=True)
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    if read_only:
        read_only_root(monkeypatch, tmp_path)
    rows, left = status(make_cfg(str(tmp_path), **{"a.n": 5000}), registry=REGISTRY)
    assert [r["cached"] for r in rows] == ["damaged", True, True]
    assert [r["kind"] for r in left] == ["tmp"]
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")} == before  # nothing moved, made or touched
    _print_status(rows, left)
    out = capsys.readouterr().out
    assert out.splitlines()[1].split()[:3] == ["a", arts["a"].key, "damaged"] and "missing" in out


def _big_files(ctx):
    rng = np.random.default_rng(int(ctx.cfg.a.n))
    ctx.out.file("gaussians.ply").write_bytes(rng.integers(0, 255, 1_500_000, dtype=np.uint8).tobytes())
    ctx.out.file("topdown.png").write_bytes(rng.integers(0, 255, 1_200_000, dtype=np.uint8).tobytes())
    return {}


def _read_big(ctx):
    a = ctx.inputs["a"]
    ctx.out.attrs["n"] = len(a.file("gaussians.ply").read_bytes()) + len(a.file("topdown.png").read_bytes())
    return {}


BIG = {"a": Stage(StageSpec("a", 1, (), ("a",)), _big_files), "b": Stage(StageSpec("b", 1, ("a",), ("b",)), _read_big)}


@pytest.mark.parametrize("name", ["gaussians.ply", "topdown.png"])
def test_large_file_is_hashed_when_read_and_recomputed(tmp_path, name):
    """Above verify_small_bytes a file is not hashed before use; Artifact.file hashes it when a stage
    reads it, the runner then verifies the input fully, moves it aside, recomputes it and retries."""
    arts = _run(tmp_path, registry=BIG, stage="b")
    p = arts["a"].path / name
    assert p.stat().st_size > (1 << 20)
    b = bytearray(p.read_bytes())
    b[len(b) // 2] ^= 0xFF
    p.write_bytes(bytes(b))
    assert Artifact(arts["a"].path).problem("small") is None  # the pre-use check does not see it ...
    with pytest.raises(DamagedArtifact, match=f"{name}: content differs from the manifest"):
        Artifact(arts["a"].path).file(name)  # ... the read does
    shutil.rmtree(arts["b"].path)
    msgs: list[str] = []
    again = _run(tmp_path, msgs, registry=BIG, stage="b")
    assert any("damaged input (a)" in m for m in msgs), msgs
    assert again["b"].attrs["n"] == 2_700_000 and again["a"].problem("full") is None
