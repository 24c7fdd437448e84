"""A killed parent leaves no worker behind: ``kill -9`` of a process running a pool of
:func:`pipeline.workers.process_pool` (navigate's ``_run_parallel`` included) ends its workers and
multiprocessing's resource tracker within seconds, and ``status`` then shows no live writer."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest

from pipeline.workers import live_pids

REPO = Path(__file__).resolve().parents[2]

#: a parent that starts two workers through pipeline.workers, lets them go idle (or keeps them busy), and waits
_GENERIC = """
import os, sys, time
from pipeline.workers import process_pool

def mark(d):
    open(os.path.join(d, str(os.getpid())), "w").close()
    while len(os.listdir(d)) < 2:          # one task per worker: the first to start must not take both
        time.sleep(0.05)
    if os.environ.get("T_BUSY") == "1":
        time.sleep(600)
    return os.getpid()

if __name__ == "__main__":
    d = sys.argv[1]
    with process_pool(2) as ex:
        futs = [ex.submit(mark, d) for _ in range(2)]
        time.sleep(600)
"""

#: the real navigate fan-out (_run_parallel, _worker_init, _worker_run) with its heavy parts replaced by stand-ins:
#: spawned workers re-run this file's top level (as __mp_main__), so the stand-ins are in effect there too.
#: The parent also holds a store key's lock and tmp dir as the navigate stage does while it runs.
_NAVIGATE = """
import os, sys, time, types
import pipeline.nav.episodes as episodes
import pipeline.nav.run as run
import pipeline.nav.verify as verify
import pipeline.perception as perception

def run_method(name, *a, **k):
    open(os.path.join(os.environ["T_MARKS"], str(os.getpid())), "w").close()
    time.sleep(600)

episodes.run_method = run_method
run.build_sim = lambda scene, explore_cfg, on_observe=None: types.SimpleNamespace(intrinsics=None)
verify.build_verifier = lambda *a, **k: None
perception.build_segmenter = lambda *a, **k: None
perception.build_encoder = lambda *a, **k: None

if __name__ == "__main__":
    from pipeline.store import Store
    store = Store(sys.argv[1])
    lock = store.lock("tiny", "navigate", "0123456789abcdef")
    lock.acquire()
    writer = store.begin("tiny", "navigate", "0123456789abcdef")
    units = [("lagmemo", False, None, {}, "rank", 0), ("vlmaps", False, None, {}, "rank", 0)]
    run._run_parallel(units, 2, (None, None, None, None, None), ({}, None, {0: (0.0, 0.0, 0.0)}, None, 30.0, 8), False)
"""


def _start(tmp_path: Path, code: str, arg: Path, marks: Path, env: dict) -> tuple[subprocess.Popen, list[int]]:
    """Start the parent script; wait until both workers marked themselves; (parent, every descendant pid)."""
    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent(code))
    marks.mkdir(exist_ok=True)
    p = subprocess.Popen([sys.executable, str(script), str(arg)], cwd=REPO, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, env={**os.environ, "PYTHONPATH": str(REPO), "T_MARKS": str(marks), **env})
    t0 = time.monotonic()
    while len(list(marks.iterdir())) < 2:
        if p.poll() is not None:
            pytest.fail(f"the parent exited early: {p.stderr.read().decode()[-2000:]}")
        if time.monotonic() - t0 > 240:
            p.kill()
            pytest.fail("the workers never started")
        time.sleep(0.2)
    kids = [c.pid for c in psutil.Process(p.pid).children(recursive=True)]
    workers = {int(f.name) for f in marks.iterdir()}
    assert workers <= set(kids) and len(kids) >= 3           # two workers and the resource tracker
    return p, kids


def _kill_and_wait(p: subprocess.Popen, kids: list[int], timeout_s: float = 20.0) -> list[int]:
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=30)
    t0 = time.monotonic()
    while live_pids(kids) and time.monotonic() - t0 < timeout_s:
        time.sleep(0.2)
    left = live_pids(kids)
    for pid in left:                                          # do not leave them to the next test
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return left


@pytest.mark.parametrize("busy", [False, True])
def test_killed_parent_leaves_no_idle_or_busy_worker(tmp_path, busy):
    p, kids = _start(tmp_path, _GENERIC, tmp_path / "marks", tmp_path / "marks", {"T_BUSY": "1" if busy else "0"})
    assert _kill_and_wait(p, kids) == []


def test_poll_alone_ends_an_orphan_where_the_kernel_signal_is_missing(tmp_path, monkeypatch):
    """The parent-pid poll is the fallback (and the only guard off Linux): with the signal disabled the
    workers still exit after the parent's death."""
    code = _GENERIC.replace("from pipeline.workers import process_pool",
                            "import pipeline.workers as w\nw._parent_death_signal = lambda: False\n"
                            "from pipeline.workers import process_pool")
    p, kids = _start(tmp_path, code, tmp_path / "marks", tmp_path / "marks", {"T_BUSY": "0"})
    assert _kill_and_wait(p, kids) == []


def test_killed_navigate_fan_out_leaves_no_worker_and_no_live_writer(tmp_path):
    from pipeline.store import Store

    root = tmp_path / "root"
    p, kids = _start(tmp_path, _NAVIGATE, root, tmp_path / "marks", {})
    (row,) = Store(root).leftovers("tiny")
    assert row["kind"] == "writing" and row["pid"] == p.pid   # status names the live writer by pid
    assert _kill_and_wait(p, kids) == []
    (row,) = Store(root).leftovers("tiny")
    assert row["kind"] == "tmp"                               # nobody holds the key's lock any more
