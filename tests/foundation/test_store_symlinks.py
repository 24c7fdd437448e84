"""A symlink inside an artifact is damage, like an unlisted file: shown by ``status``, moved aside and
recomputed by a run, removed by ``clean``, never served, whatever it points at (identical bytes outside
the root included) and whatever ``runtime.verify`` says."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pipeline.runner import status
from pipeline.store import DamagedArtifact, Store
from tests.foundation.toy_pipeline import REGISTRY, make_cfg
from pipeline.runner import run_target


def _run(root, msgs=None, **over):
    return run_target(make_cfg(str(root), **over), registry=REGISTRY,
                      report=(msgs.append if msgs is not None else lambda m: None))


def _links(base: Path) -> list[Path]:
    return [p for p in base.rglob("*") if p.is_symlink()]


def _relink(path: Path, target: Path) -> None:
    """Replace ``path`` by a symlink to ``target``, a byte-identical copy of it."""
    shutil.copyfile(path, target)
    path.unlink()
    path.symlink_to(target)


def _targets(arts, what: str) -> tuple[str, Path]:
    """(stage, the listed file of that stage's artifact) replaced by a symlink: a parquet table or a zarr chunk."""
    if what == "parquet":
        return "c", arts["c"].path / "result.parquet"
    (chunk,) = [p for p in (arts["a"].path / "data.zarr" / "x" / "c").rglob("*") if p.is_file()]
    return "a", chunk


@pytest.mark.parametrize("verify", ["small", "full"])
@pytest.mark.parametrize("what", ["parquet", "chunk"])
@pytest.mark.parametrize("where", ["outside", "inside"])
def test_a_symlinked_file_is_damage_shown_moved_aside_and_recomputed(tmp_path, verify, what, where):
    root, outside = tmp_path / "root", tmp_path / "outside"
    outside.mkdir()
    over = {"runtime.verify": verify}
    arts = _run(root, **over)
    want = {n: a.key for n, a in arts.items()}
    stage, f = _targets(arts, what)
    before = f.read_bytes()
    target = outside / f.name if where == "outside" else f.with_name(f.name + ".copy")
    _relink(f, target)
    assert f.read_bytes() == before and f.stat().st_size == len(before)   # same bytes, same size: only the link differs

    problem = arts[stage].problem(verify)
    assert problem is not None and "a symlink" in problem and str(f) in problem
    rows, _ = status(make_cfg(str(root), **over), registry=REGISTRY)
    assert {r["stage"]: r["cached"] for r in rows}[stage] == "damaged"
    assert f.is_symlink()                                                # status changes nothing

    msgs: list[str] = []
    again = _run(root, msgs, **over)                                     # the run recomputes it
    assert {n: a.key for n, a in again.items()} == want
    assert any(m.startswith(f"[{stage}] computing") for m in msgs)
    assert not _links(again[stage].path) and again[stage].problem("full") is None
    (aside,) = (root / "toy" / stage).glob("*.corrupt-*")
    assert _links(aside)
    if what == "parquet":
        assert again["c"].table("result")["value"].tolist() == [45.0]   # sum(0..9): the recomputed table
    removed = Store(root).clean("toy")
    assert removed == [aside] and not aside.exists()
    if where == "outside":
        assert target.read_bytes() == before                             # the link's target is never touched


def test_clean_removes_an_artifact_with_a_symlink_that_no_run_moved_aside(tmp_path):
    root, outside = tmp_path / "root", tmp_path / "outside"
    outside.mkdir()
    arts = _run(root)
    _relink(arts["c"].path / "result.parquet", outside / "result.parquet")
    store = Store(root)
    (row,) = store.leftovers("toy", verify=True)
    assert row["kind"] == "damaged" and "a symlink" in row["problem"]
    assert store.clean("toy") == [arts["c"].path] and not arts["c"].path.exists()
    assert (outside / "result.parquet").is_file()                       # only the link was removed


def test_reading_a_symlinked_table_through_the_api_is_damage(tmp_path):
    """An Artifact object opened before the link appeared does not serve it either."""
    arts = _run(tmp_path / "root")
    c = Store(tmp_path / "root").get("toy", "c", arts["c"].key)
    f = c.path / "result.parquet"
    _relink(f, f.with_name("copy.bin"))
    with pytest.raises(DamagedArtifact, match="a symlink"):
        c.table("result")


def test_a_symlinked_manifest_or_folder_is_damage(tmp_path):
    arts = _run(tmp_path / "root")
    m = arts["c"].path / "manifest.json"
    _relink(m, tmp_path / "manifest.json")
    assert "manifest.json: a symlink" in arts["c"].problem()
    a = arts["a"].path / "data.zarr" / "x"
    shutil.copytree(a, tmp_path / "x")
    shutil.rmtree(a)
    a.symlink_to(tmp_path / "x", target_is_directory=True)
    assert "a symlink" in arts["a"].problem("full")
