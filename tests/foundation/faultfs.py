"""Test helper: a full disk or a read-only mount, for the command line's tests.

:func:`fault_root` gives an artifact root where every write fails: as root (CI) a real tmpfs, filled
(``full``) or mounted read-only (``readonly``); without root, or with ``kind="hook"``, the same faults
injected into the subprocess by ``fault_hook/sitecustomize.py`` (every open for writing, mkdir and
replace under the root raises ENOSPC / EROFS).
"""

from __future__ import annotations

import builtins
import errno
import io
import os
import subprocess
from contextlib import contextmanager
from pathlib import Path

HOOK_DIR = Path(__file__).resolve().parent / "fault_hook"
ERRNO = {"full": errno.ENOSPC, "readonly": errno.EROFS}


def fail_writes(paths: list[str], code: int, patch=setattr) -> None:
    """Every write under one of ``paths`` raises OSError(``code``): opening a file for writing, mkdir, replace;
    on a read-only disk (EROFS) removing files and folders too (a full disk still lets them go)."""
    real_open, real_os_open, real_mkdir, real_replace = builtins.open, os.open, os.mkdir, os.replace
    real_unlink, real_rmdir = os.unlink, os.rmdir
    roots = [os.path.abspath(p) for p in paths]

    def under(p, dir_fd=None) -> bool:
        try:
            p = os.fspath(p)
        except TypeError:  # a file descriptor
            return False
        if dir_fd is not None and not os.path.isabs(p):
            p = os.path.join(os.readlink(f"/proc/self/fd/{dir_fd}"), p)
        a = os.path.abspath(p)
        return any(a == r or a.startswith(r + os.sep) for r in roots)

    def unlink(path, *a, dir_fd=None, **k):
        if under(path, dir_fd):
            raise err(path)
        return real_unlink(path, *a, dir_fd=dir_fd, **k)

    def rmdir(path, *a, dir_fd=None, **k):
        if under(path, dir_fd):
            raise err(path)
        return real_rmdir(path, *a, dir_fd=dir_fd, **k)

    def err(p):
        return OSError(code, os.strerror(code), str(p))

    def open_(file, mode="r", *a, **k):
        if under(file) and any(c in mode for c in "wax+"):
            raise err(file)
        return real_open(file, mode, *a, **k)

    def os_open(path, flags, *a, **k):
        if under(path) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            raise err(path)
        return real_os_open(path, flags, *a, **k)

    def mkdir(path, *a, **k):
        if under(path):
            raise err(path)
        return real_mkdir(path, *a, **k)

    def replace(src, dst, *a, **k):
        if under(src) or under(dst):
            raise err(dst)
        return real_replace(src, dst, *a, **k)

    patches = [(builtins, "open", open_), (io, "open", open_), (os, "open", os_open), (os, "mkdir", mkdir),
               (os, "replace", replace)]
    if code == errno.EROFS:
        patches += [(os, "unlink", unlink), (os, "remove", unlink), (os, "rmdir", rmdir)]
    for mod, name, fn in patches:
        patch(mod, name, fn)


def hook_env(paths: list[Path], fault: str) -> dict:
    """Environment for a subprocess in which every write under ``paths`` fails as on a ``fault`` disk."""
    return {"LAGMEMO_TEST_FAULT": f"{fault}:" + os.pathsep.join(str(p) for p in paths),
            "PYTHONPATH": os.pathsep.join([str(HOOK_DIR), str(HOOK_DIR.parents[2])])}


def _mount(d: Path, opts: str) -> bool:
    return subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(d)], capture_output=True).returncode == 0


def _remount_ro(d: Path) -> bool:
    return subprocess.run(["mount", "-o", "remount,ro", str(d)], capture_output=True).returncode == 0


@contextmanager
def fault_root(base: Path, fault: str, kind: str = "tmpfs", setup=None):
    """(artifact root, extra environment) where every write fails (``fault``: full or readonly). ``setup(root)``
    runs first, while the root is still writable (to plant leftovers). ``kind="tmpfs"`` needs root and mount;
    without them it falls back to the hook, so the test never skips."""
    root = Path(base) / f"root-{fault}-{kind}"
    root.mkdir(parents=True)
    mounted = kind == "tmpfs" and os.geteuid() == 0 and _mount(root, "size=64k,mode=0755")
    try:
        if setup is not None:
            setup(root)
        if mounted:
            if fault == "full":
                with open(root / "fill.bin", "wb", buffering=0) as fh:    # fill the 64 kB tmpfs to the last byte
                    try:
                        while fh.write(b"\0" * 512):
                            pass
                    except OSError:
                        pass
            elif not _remount_ro(root):
                raise RuntimeError(f"cannot remount {root} read-only")
            yield root, {}
        else:
            yield root, hook_env([root], fault)
    finally:
        if mounted:
            subprocess.run(["umount", "-l", str(root)], capture_output=True)
