"""A full disk, a read-only root and a root that is a file: ``run``, ``status`` and ``clean`` give one line
and exit 2 / 3 (or work), Hydra creates nothing under a root it has not checked, and no tmp folder is left.

The disk faults are real (a 64 kB tmpfs, filled or remounted read-only) where the tests run as root, and
injected into the subprocess otherwise (tests/foundation/faultfs.py); both kinds run here.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.foundation.faultfs import fault_root, hook_env

REPO = Path(__file__).resolve().parents[2]
TMP_NAME = "0123456789abcdef.tmp-0123456789ab"       # a killed run's leftover tmp dir (the store's own name)


def cli(args: list[str], root: Path, env: dict | None = None, timeout: int = 300) -> subprocess.CompletedProcess:
    e = {**os.environ, "PYTHONPATH": str(REPO), "LAGMEMO_ARTIFACTS": str(root), **(env or {})}
    return subprocess.run([sys.executable, "-m", "pipeline", *args, "scene=tiny", "runtime.progress=false"], cwd=REPO,
                          env=e, capture_output=True, text=True, timeout=timeout)


def tree(base: Path) -> set[str]:
    return {p.relative_to(base).as_posix() for p in base.rglob("*")} if base.is_dir() else set()


def one_line(r: subprocess.CompletedProcess) -> str:
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr + r.stdout and "Logging error" not in r.stderr, r.stderr
    return lines[0]


def _leftover(root: Path) -> Path:
    d = root / "tiny" / "goals" / TMP_NAME
    d.mkdir(parents=True)
    (d / "part.bin").write_bytes(b"x" * 1000)
    return d


@pytest.mark.parametrize("kind", ["tmpfs", "hook"])
@pytest.mark.parametrize("fault", ["full", "readonly"])
def test_status_clean_and_run_on_a_full_or_read_only_root(tmp_path, kind, fault):
    with fault_root(tmp_path, fault, kind, setup=_leftover) as (root, env):
        before = tree(root)
        r = cli(["status", "stage=goals"], root, env)                  # status works: it writes nothing
        assert r.returncode == 0 and r.stderr == "", r.stderr
        assert "goals" in r.stdout and "leftover tmp dir" in r.stdout and tree(root) == before

        r = cli(["stage=goals"], root, env)                            # a run that must write: one line, exit 3
        assert r.returncode == 3, r.stderr
        line = one_line(r)
        assert line.startswith("stage failed: stage goals: OSError: ")
        assert ("No space left on device" if fault == "full" else "Read-only file system") in line
        assert all(p.endswith(".lock") for p in tree(root) - before)   # the key's lock at most: no tmp dir, no Hydra dir

        r = cli(["clean"], root, env)
        if fault == "full":                                            # the command that frees space works
            assert r.returncode == 0 and r.stderr == "", r.stderr
            assert "1 directory removed" in r.stdout and not (root / "tiny" / "goals" / TMP_NAME).exists()
        else:                                                          # nothing can be removed: said in one line
            assert r.returncode == 3, r.stderr
            line = one_line(r)
            assert "could not remove 1 of 1 directory" in line and "Read-only file system" in line
            assert (root / "tiny" / "goals" / TMP_NAME).is_dir()


@pytest.mark.parametrize("args, under", [(["status"], False), (["clean"], False), (["stage=goals"], False),
                                         (["status"], True)])
def test_a_root_that_is_a_file_is_one_line_exit_2(tmp_path, args, under):
    f = tmp_path / "store"
    f.write_text("not a folder")
    root = f / "sub" if under else f
    r = cli(args, root)
    assert r.returncode == 2, r.stderr
    line = one_line(r)
    assert line.startswith(f"error: paths.artifacts={root} ") and "not a folder" in line
    assert f.read_text() == "not a folder" and sorted(p.name for p in tmp_path.iterdir()) == ["store"]


def test_a_sweep_over_a_root_that_is_a_file_is_one_line_exit_2(tmp_path):
    f = tmp_path / "store"
    f.write_text("not a folder")
    r = cli(["-m", "stage=goals", "scene.seed=0,1"], f)
    assert r.returncode == 2, r.stderr
    assert one_line(r).startswith(f"error: paths.artifacts={f} is a file") and f.read_text() == "not a folder"


def test_with_no_writable_folder_anywhere_hydra_writes_nothing(tmp_path):
    """The root and the temp dir's Hydra folder both full: status still works, and writes no file at all."""
    root, tmp = tmp_path / "root", tmp_path / "tmp"           # a private temp dir: other runs on the machine
    root.mkdir()
    tmp.mkdir()
    env = {**hook_env([root, tmp / "lagmemo-hydra"], "full"), "TMPDIR": str(tmp)}
    probe = ("from pathlib import Path; from pipeline.config import choose_hydra_base; "
             f"print(choose_hydra_base(Path({str(root)!r})))")
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO, env={**os.environ, **env}, capture_output=True, text=True)
    assert out.stdout.strip() == "None", out.stderr                  # both candidates refused: no Hydra outputs
    r = cli(["status", "stage=goals"], root, env)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert "goals" in r.stdout and tree(root) == set() and not (tmp / "lagmemo-hydra").exists()
    assert not (REPO / "result.json").exists() and not (REPO / ".hydra").exists()


def test_hydra_folder_goes_to_the_temp_dir_when_the_root_is_full(tmp_path, monkeypatch):
    from pipeline import config

    root = tmp_path / "root"
    real = config._probe_dir
    monkeypatch.setattr(config, "_temp_hydra_base", lambda: tmp_path / "tmp" / "lagmemo-hydra")
    try:
        assert config.choose_hydra_base(root, nbytes=1024) == root / "_hydra"
        d = Path(config.hydra_dir(str(root)))
        assert d.is_dir() and d.parent.parent == root / "_hydra" / "runs" and not list(d.iterdir())
        config._probe_dir = lambda d, n: False if str(d).startswith(str(root)) else real(d, n)
        assert config.choose_hydra_base(root / "x", nbytes=1024) == config._temp_hydra_base()
        assert str(config.hydra_dir(str(root / "x"))).startswith(str(config._temp_hydra_base()))
        config._probe_dir = lambda d, n: False
        assert config.choose_hydra_base(root, nbytes=1024) is None and config.hydra_outputs_off()
        assert config.hydra_dir(str(root)) == os.getcwd()
    finally:
        config._probe_dir = real
        config._HYDRA_BASE.clear()


def test_probe_leaves_nothing_on_a_full_disk(tmp_path, monkeypatch):
    from pipeline import config
    from tests.foundation.faultfs import fail_writes

    root = tmp_path / "root"
    root.mkdir()
    real_open = open

    def full_on_write(file, mode="r", *a, **k):           # mkdir succeeds (as on tmpfs), the first write fails
        fh = real_open(file, mode, *a, **k)
        if "w" in mode and str(file).startswith(str(root)):
            fh.close()
            raise OSError(28, "No space left on device", str(file))
        return fh

    import builtins

    monkeypatch.setattr(builtins, "open", full_on_write)
    assert config._probe_dir(root / "_hydra" / "runs" / "a" / "b", 1024) is False
    assert tree(root) == set()
    monkeypatch.undo()
    fail_writes([str(root)], 30, monkeypatch.setattr)
    assert config._probe_dir(root / "_hydra" / "runs" / "a", 1024) is False and tree(root) == set()


def test_log_file_on_a_full_disk_is_one_warning_not_a_traceback(tmp_path, capsys):
    from pipeline.logfile import TolerantFileHandler

    class FullStream:
        def write(self, s):
            raise OSError(28, "No space left on device")

        def flush(self):
            pass

        def close(self):
            pass

    h = TolerantFileHandler(str(tmp_path / "run.log"))
    assert not (tmp_path / "run.log").exists()                   # opened at the first record only
    h.stream = FullStream()
    seen: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record):
            seen.append(record.getMessage())

    log = logging.getLogger("pipeline")
    keep = Keep()
    log.addHandler(keep)
    log.addHandler(h)
    try:
        for i in range(5):
            log.warning("record %d", i)
    finally:
        log.removeHandler(h)
        log.removeHandler(keep)
    assert "Logging error" not in capsys.readouterr().err
    assert h.failed is not None and sum("cannot be written" in m for m in seen) == 1
    assert seen[0] == "record 0" and seen[-1] == "record 4"     # the run's own records still reach the console


def test_runs_log_through_the_tolerant_file_handler():
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from pipeline.config import CONF_DIR

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", return_hydra_config=True)
    GlobalHydra.instance().clear()
    assert cfg.hydra.job_logging.handlers.file["class"] == "pipeline.logfile.TolerantFileHandler"
    assert cfg.hydra.job_logging.root.handlers == ["console", "file"]
