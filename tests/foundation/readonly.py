"""Test helper: make every write under a folder fail as on a read-only mount (root ignores chmod)."""

import errno
import os


def read_only_root(monkeypatch, root):
    """Every write under ``root`` fails with EROFS (as on a read-only mount; root ignores chmod)."""
    import builtins
    import io

    real_open, real_os_open, real_mkdir, real_replace = builtins.open, os.open, os.mkdir, os.replace

    def under(p) -> bool:
        return str(os.path.abspath(p)).startswith(str(root))

    def ro(p):
        return OSError(errno.EROFS, "Read-only file system", str(p))

    def open_(file, mode="r", *a, **k):
        if under(file) and any(c in mode for c in "wax+"):
            raise ro(file)
        return real_open(file, mode, *a, **k)

    def os_open(path, flags, *a, **k):
        if under(path) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            raise ro(path)
        return real_os_open(path, flags, *a, **k)

    def mkdir(path, *a, **k):
        if under(path):
            raise ro(path)
        return real_mkdir(path, *a, **k)

    def replace(src, dst, *a, **k):
        if under(src) or under(dst):
            raise ro(dst)
        return real_replace(src, dst, *a, **k)

    for mod, name, fn in ((builtins, "open", open_), (io, "open", open_), (os, "open", os_open),
                          (os, "mkdir", mkdir), (os, "replace", replace)):
        monkeypatch.setattr(mod, name, fn)
