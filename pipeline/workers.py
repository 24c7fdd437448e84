"""Process pools whose workers die with their parent.

A ``ProcessPoolExecutor`` worker blocks on its call queue; when the parent is killed (``kill -9``, the
OOM killer, a cluster's pre-emption) nothing tells it, and it stays alive under PID 1 with all its
memory, together with multiprocessing's resource tracker (which waits for its last user). Workers
started through :func:`process_pool` watch their parent two ways:

* Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``, so the kernel kills the worker the moment the parent
  process dies (the pool creates its workers from the thread that submits, which outlives them);
* everywhere: a daemon thread that polls ``os.getppid()`` every :data:`PARENT_POLL_S` seconds and
  exits the worker once it has been re-parented (also covers a parent that died before the worker
  got to install the signal).

Once every worker is gone the resource tracker sees the end of its pipe and exits too.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from typing import Any, Callable

#: seconds between two checks of a worker's parent pid. A liveness poll, not a tuning value: it bounds how
#: long an orphaned worker outlives its parent where the kernel's parent-death signal is unavailable.
PARENT_POLL_S = 1.0

#: Linux prctl option: the signal the calling process gets when its parent dies (linux/prctl.h)
_PR_SET_PDEATHSIG = 1


def _parent_death_signal() -> bool:
    """Ask the kernel to SIGKILL this process when its parent dies; False where it cannot (not Linux)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch(parent_pid: int, poll_s: float) -> None:
    while True:
        if os.getppid() != parent_pid:
            os._exit(1)                      # no cleanup: the parent that would collect results is gone
        time.sleep(poll_s)


def die_with_parent(parent_pid: int, poll_s: float = PARENT_POLL_S) -> None:
    """Make this (worker) process exit when process ``parent_pid`` dies: call it first in the worker."""
    _parent_death_signal()
    if os.getppid() != parent_pid:           # the parent died before the signal was installed
        os._exit(1)
    threading.Thread(target=_watch, args=(parent_pid, float(poll_s)), name="parent-watch", daemon=True).start()


def _init(parent_pid: int, poll_s: float, initializer: Callable[..., Any] | None, initargs: tuple) -> None:
    die_with_parent(parent_pid, poll_s)
    if initializer is not None:
        initializer(*initargs)


def process_pool(workers: int, initializer: Callable[..., Any] | None = None, initargs: tuple = (),
                 poll_s: float = PARENT_POLL_S):
    """A ``ProcessPoolExecutor`` of ``workers`` spawned processes (no fork: no inherited locks, threads or
    file locks) that each run :func:`die_with_parent` before ``initializer(*initargs)``."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(int(workers), mp_context=mp.get_context("spawn"), initializer=_init,
                               initargs=(os.getpid(), float(poll_s), initializer, tuple(initargs)))


def live_pids(pids) -> list[int]:
    """The processes of ``pids`` still running (zombies and vanished ones excluded)."""
    import psutil

    out = []
    for pid in pids:
        try:
            if psutil.Process(int(pid)).status() != psutil.STATUS_ZOMBIE:
                out.append(int(pid))
        except psutil.NoSuchProcess:
            pass
    return out
