"""Artifact store: versioned, content-keyed stage outputs on a (possibly shared) filesystem.

Layout::

    <root>/<scene>/<stage>/<key>/            complete artifact (has manifest.json)
    <root>/<scene>/<stage>/<key>.tmp-<uuid>/ being written, or garbage from a killed run
    <root>/<scene>/<stage>/<key>.lock        inter-process lock (fcntl, works across NFS hosts)
    <root>/<scene>/latest.json               keys of the latest run of each stage

    <root>/<scene>/<stage>/<key>.corrupt-<time>/  a damaged artifact moved aside (``clean`` removes it)

A directory is complete iff it is named ``<key>`` and holds a ``manifest.json``
with every required field. Writers fill ``<key>.tmp-<uuid>/``, write the
manifest last, then ``os.replace`` the directory into place, so a killed
process never leaves an artifact that a later run would take as complete.

Verified reads: the manifest lists every file with its size in bytes and its
xxh3-64 content hash (computed from the bytes as they are written: zarr chunks
through :class:`_HashingStore`, parquet through an in-memory buffer; other
files at commit). :meth:`Store.get` checks every size always and the hashes
of files up to ``small_bytes`` (``verify="small"``) or of all files
(``verify="full"``); zarr chunks also carry a crc32c checksum, so a damaged
chunk fails on read whatever the mode. Any file under an artifact that the
manifest does not list is damage too (a planted chunk where zarr expects a fill
value), and so is a symlink anywhere under an artifact (a listed file or chunk
replaced by a link, even to identical bytes: the store only writes regular
files, so a link is never followed or served); :meth:`Artifact.arrow` /
:meth:`Artifact.file` hash the file they open whatever its size. A damaged or incomplete artifact is moved aside as
``<key>.corrupt-<UTC time>`` and reported as missing, so the runner recomputes
it; :meth:`Store.check` (``status``) reports without moving.

Confinement: scene, stage and key names match :data:`NAME_RE` and every path is
checked to resolve inside the root (:func:`confined`); :meth:`Store.clean`
removes only the names the store creates (:data:`KEY_RE`, :data:`TMP_RE`,
:data:`CORRUPT_RE`).
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import socket
import stat
import time
import uuid
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import xxhash
import zarr
from filelock import FileLock, Timeout
from zarr.codecs import Crc32cCodec, ZstdCodec
from zarr.storage import LocalStore

from pipeline.errors import UserError

log = logging.getLogger("pipeline.store")

MANIFEST = "manifest.json"
#: the writer's pid/host/start time while a tmp dir is being filled (removed before the manifest is written)
WRITER_INFO = "_writer.json"
#: bumped when the manifest layout changes; older manifests count as incomplete (recomputed)
MANIFEST_VERSION = 2
#: fields without which a manifest is incomplete
REQUIRED_FIELDS = ("manifest_version", "key", "stage", "version", "end_time", "files")
#: verification modes of :meth:`Store.get` (``runtime.verify``)
VERIFY_MODES = ("small", "full")
#: zarr codecs of every written array: zstd (zarr's default level) then a crc32c checksum per chunk
CODECS = dict(compressors=[ZstdCodec(level=0, checksum=False), Crc32cCodec()])

#: scene, stage and key names: each names one folder under the root, so no '/', '.', '..' or spaces
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,127}")
#: the names the store itself creates inside a stage folder (the only ones ``clean`` removes):
#: ``<key>`` (16 hex digits, :func:`pipeline.runner.compute_key`), ``<key>.tmp-<12 hex>`` and
#: ``<key>.corrupt-<UTC time>``
KEY_RE = re.compile(r"[0-9a-f]{16}")
TMP_RE = re.compile(r"([0-9a-f]{16})\.tmp-[0-9a-f]{12}")
CORRUPT_RE = re.compile(r"([0-9a-f]{16})\.corrupt-\d{8}T\d{6}\.\d{6}Z")


def check_name(value: Any, what: str) -> str:
    """``value`` if it is a safe folder name (:data:`NAME_RE`), else a one-line UserError naming ``what``."""
    if not isinstance(value, str) or not NAME_RE.fullmatch(value):
        raise UserError(f"{what}={value!r} is not a valid name: use 1-128 letters, digits, '_' or '-', starting "
                        f"with a letter or digit (it names a folder under the artifact root)")
    return value


def confined(base: Path, path: Path, what: str = "path") -> Path:
    """``path`` if it resolves (symlinks followed) inside ``base``, else a one-line UserError."""
    rb, rp = Path(base).resolve(), Path(path).resolve()
    if rp != rb and rb not in rp.parents:
        raise UserError(f"{what} {path} resolves to {rp}, outside {rb}; refusing to read or write there")
    return path


def check_root(root: Path) -> Path:
    """``root`` if it is a folder or can be made one (its nearest existing parent is a folder), else a
    one-line UserError: a root that is a file (or lies under one) holds no store. Changes nothing, so
    every command checks it before anything is written (``python -m pipeline``: before Hydra starts)."""
    root = Path(root)
    p = root
    while not p.exists() and not p.is_symlink() and p != p.parent:
        p = p.parent
    if not p.is_dir():
        what = "is a file, not a folder" if p == root else f"lies under {p}, which is a file, not a folder"
        if p == root and not root.exists():
            what = "is a broken symlink, not a folder"
        raise UserError(f"paths.artifacts={root} {what}; point paths.artifacts (or LAGMEMO_ARTIFACTS) at a folder")
    return root


def file_hash(path: Path, block: int = 1 << 22) -> str:
    """xxh3-64 hex digest of a file's bytes."""
    h = xxhash.xxh3_64()
    with open(path, "rb") as fh:
        while chunk := fh.read(block):
            h.update(chunk)
    return h.hexdigest()


class _HashingStore(LocalStore):
    """A zarr LocalStore that records the size and xxh3-64 hash of every object it writes."""

    def __init__(self, root: Path, record: dict[str, tuple[int, str]], prefix: str):
        super().__init__(str(root))
        self._record, self._prefix = record, prefix

    async def _set(self, key: str, value, exclusive: bool = False) -> None:
        try:
            await super()._set(key, value, exclusive=exclusive)
        except OSError as e:  # zarr's atomic write does not name the file (e.g. a full disk)
            if e.filename or not e.errno:
                raise
            raise OSError(e.errno, e.strerror, str(self.root / key)) from e
        raw = value.as_numpy_array()
        self._record[f"{self._prefix}/{key}"] = (int(raw.nbytes), xxhash.xxh3_64(raw).hexdigest())


def dir_size(path: Path) -> int:
    """Total size in bytes of the files under ``path``."""
    return sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file())


class DamagedArtifact(UserError):
    """A file read through the :class:`Artifact` API differs from what its manifest says."""


class Artifact:
    """A complete, read-only stage output."""

    def __init__(self, path: Path):
        self.path = Path(path)
        mpath = self.path / MANIFEST
        try:
            self.manifest: dict = json.loads(mpath.read_text())
        except (OSError, ValueError) as e:  # ValueError: JSONDecodeError, bad UTF-8
            raise UserError(f"artifact {self.path} is unreadable ({e.__class__.__name__}); remove it or run `python -m pipeline clean`") from e
        if not isinstance(self.manifest, dict):
            raise UserError(f"artifact {self.path} is unreadable (its manifest is a JSON {type(self.manifest).__name__}, "
                            f"not an object); remove it or run `python -m pipeline clean`")
        #: files whose manifest hash has been checked on this object (see :meth:`_verified`)
        self._hashed: set[str] = set()
        self.key: str = self.manifest.get("key", self.path.name)
        self.stage: str = self.manifest.get("stage", self.path.parent.name)

    def problem(self, mode: str = "small", small_bytes: int = 1 << 20) -> str | None:
        """None if the artifact is complete and intact, else one line naming the first problem.

        Sizes are always compared; hashes of files up to ``small_bytes`` (``mode="small"``)
        or of every file (``mode="full"``).
        """
        if mode not in VERIFY_MODES:
            raise UserError(f"runtime.verify must be one of {', '.join(VERIFY_MODES)}, got {mode!r}")
        m = self.manifest
        missing = [f for f in REQUIRED_FIELDS if f not in m]
        if missing:
            return f"{self.path / MANIFEST}: incomplete manifest (no {', '.join(missing)})"
        if m["manifest_version"] != MANIFEST_VERSION or not isinstance(m["files"], dict):
            return f"{self.path / MANIFEST}: manifest version {m['manifest_version']} (expected {MANIFEST_VERSION})"
        for rel, info in sorted(m["files"].items()):
            if not isinstance(rel, str) or rel.startswith("/") or ".." in rel.split("/"):
                return f"{self.path / MANIFEST}: lists {rel!r}, a path outside the artifact"
            p = self.path / rel
            try:
                st = p.lstat()
            except OSError:
                return f"{p}: missing"
            if stat.S_ISLNK(st.st_mode):     # whatever it points at, the store wrote a regular file here
                return f"{p}: a symlink where the store wrote a file"
            size = st.st_size
            if not isinstance(info, dict) or size != info.get("size"):
                return f"{p}: {size} bytes, the manifest says {info.get('size') if isinstance(info, dict) else info}"
            if (mode == "full" or size <= small_bytes) and file_hash(p) != info.get("xxh3"):
                return f"{p}: content hash differs from the manifest"
        return self._unlisted(m["files"])

    def _unlisted(self, files: dict) -> str | None:
        """One line for the first entry under the artifact that the manifest does not list (a planted
        zarr chunk where a fill value belongs, a stray file, a symlink), else None."""
        listed = set(files) | {MANIFEST}
        for dirpath, dirnames, filenames in os.walk(self.path):
            d = Path(dirpath)
            for n in sorted(dirnames):
                if (d / n).is_symlink():
                    return f"{d / n}: a symlink the manifest does not list"
            for n in sorted(filenames):
                rel = (d / n).relative_to(self.path).as_posix()
                if rel not in listed:
                    return f"{d / n}: a file the manifest does not list"
                if rel == MANIFEST and (d / n).is_symlink():   # the listed files are checked in problem()
                    return f"{d / n}: a symlink where the store wrote a file"
        return None

    def _verified(self, p: Path) -> Path:
        """``p`` (inside the artifact) after checking its size and xxh3 hash against the manifest, once per
        object: files read through :meth:`arrow` and :meth:`file` (tables, PLY, PNG, ...) are hashed whatever
        their size. A mismatch raises :class:`DamagedArtifact` (inside a stage the runner then verifies the
        input fully, moves it aside and recomputes it)."""
        rel = p.relative_to(self.path).as_posix()
        if rel in self._hashed:
            return p
        info = self.manifest.get("files", {}).get(rel)
        if not isinstance(info, dict):
            raise DamagedArtifact(f"{p}: not listed in the artifact's manifest; rerun to recompute the artifact")
        if p.is_symlink():
            raise DamagedArtifact(f"{p}: a symlink where the store wrote a file (damaged); rerun to recompute the artifact")
        if p.stat().st_size != info.get("size") or file_hash(p) != info.get("xxh3"):
            raise DamagedArtifact(f"{p}: content differs from the manifest (damaged); rerun to recompute the artifact")
        self._hashed.add(rel)
        return p

    @property
    def attrs(self) -> dict:
        return self.manifest.get("attrs", {})

    @property
    def file_sizes(self) -> dict[str, int]:
        """Relative path -> size in bytes of every file the manifest lists."""
        return {k: int(v["size"]) for k, v in self.manifest.get("files", {}).items()}

    @property
    def summary(self) -> dict:
        return self.manifest.get("summary", {})

    def _existing(self, name: str) -> Path:
        p = confined(self.path, self.path / name, f"artifact file {name!r}:")
        if not p.exists():
            raise UserError(f"artifact {self.path} has no {name}: it is truncated or from another version; remove it and rerun")
        return p

    def zarr(self, name: str) -> zarr.Group:
        """Read-only zarr group ``<name>.zarr``."""
        p = self._existing(f"{name}.zarr")
        try:
            return zarr.open_group(str(p), mode="r")
        except Exception as e:  # zarr raises several types on corrupt metadata
            raise UserError(f"{p} is not a readable zarr group ({e}); remove the artifact and rerun") from e

    def arrow(self, name: str) -> pa.Table:
        """``<name>.parquet`` as a pyarrow Table."""
        p = self._existing(f"{name}.parquet")
        self._verified(p)
        try:
            return pq.read_table(p, page_checksum_verification=True)
        except Exception as e:
            raise UserError(f"{p} is not a readable parquet table ({e}); remove the artifact and rerun") from e

    def table(self, name: str) -> pd.DataFrame:
        """``<name>.parquet`` as a pandas DataFrame."""
        return self.arrow(name).to_pandas()

    def file(self, name: str) -> Path:
        """Path of any other file in the artifact (PLY, PNG, Markdown), its hash checked (:meth:`_verified`)."""
        return self._verified(self._existing(name))

    def __repr__(self) -> str:
        return f"Artifact({self.stage}/{self.key} at {self.path})"


class ArtifactWriter:
    """Writes one artifact into a temporary directory; :meth:`Store.commit` renames it into place."""

    def __init__(self, final: Path):
        self.final = Path(final)
        self.path = self.final.parent / f"{self.final.name}.tmp-{uuid.uuid4().hex[:12]}"
        self.path.mkdir(parents=True)
        self.attrs: dict[str, Any] = {}
        #: relative path -> (size, xxh3) of files hashed while they were written
        self.hashes: dict[str, tuple[int, str]] = {}
        info = self.path / WRITER_INFO
        try:
            info.write_text(json.dumps(
                {"pid": os.getpid(), "host": socket.gethostname(), "start_time": datetime.now(timezone.utc).isoformat()}))
        except BaseException as e:  # a full disk: no tmp dir is left behind by a write that never started
            shutil.rmtree(self.path, ignore_errors=True)
            if isinstance(e, OSError) and e.errno and not e.filename:   # a failed write names no file
                raise OSError(e.errno, e.strerror, str(info)) from e
            raise

    def write_arrays(self, name: str, arrays: dict[str, np.ndarray], attrs: dict | None = None,
                     chunks: dict[str, tuple] | None = None) -> Path:
        """Write ``<name>.zarr`` with one array per entry (zstd-compressed, crc32c per chunk).

        Default chunking: one chunk per leading index for arrays of rank >= 3
        (frames), one chunk otherwise.
        """
        p = confined(self.path, self.path / f"{name}.zarr", f"artifact file {name!r}:")
        g = zarr.open_group(_HashingStore(p, self.hashes, p.name), mode="w")
        for k, a in arrays.items():
            a = np.asarray(a)
            c = (chunks or {}).get(k)
            if c is None:
                c = (1,) + a.shape[1:] if a.ndim >= 3 and a.shape[0] > 0 else (a.shape if a.size else None)
            g.create_array(k, data=a, chunks=c if c else "auto", **CODECS)
        if attrs:
            g.attrs.update(_jsonable(attrs))
        return p

    def write_table(self, name: str, table: pd.DataFrame | pa.Table) -> Path:
        """Write ``<name>.parquet`` (zstd, a CRC per page that :meth:`Artifact.arrow` verifies)."""
        if isinstance(table, pd.DataFrame):
            table = pa.Table.from_pandas(table, preserve_index=False)
        p = confined(self.path, self.path / f"{name}.parquet", f"artifact file {name!r}:")
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink, compression="zstd", write_page_checksum=True)
        buf = sink.getvalue()
        try:
            p.write_bytes(buf)
        except OSError as e:  # a failed write names no file (e.g. a full disk)
            if e.filename or not e.errno:
                raise
            raise OSError(e.errno, e.strerror, str(p)) from e
        self.hashes[p.name] = (buf.size, xxhash.xxh3_64(memoryview(buf)).hexdigest())
        return p

    def file(self, name: str) -> Path:
        """Path inside the artifact for any other file (PNG, PLY, Markdown)."""
        p = confined(self.path, self.path / name, f"artifact file {name!r}:")
        p.parent.mkdir(parents=True, exist_ok=True)
        return p


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    return x


class Store:
    """The artifact root. All coordination between processes (and hosts) goes through files here.

    ``verify`` / ``small_bytes``: how :meth:`get` checks an artifact before handing it out
    (see :meth:`Artifact.problem`; ``runtime.verify``, ``runtime.verify_small_bytes``).
    """

    def __init__(self, root: str | Path, verify: str = "small", small_bytes: int = 1 << 20):
        if verify not in VERIFY_MODES:
            raise UserError(f"runtime.verify must be one of {', '.join(VERIFY_MODES)}, got {verify!r}")
        self.root = Path(root)
        self.verify, self.small_bytes = verify, int(small_bytes)

    def scene_dir(self, scene: str) -> Path:
        """``<root>/<scene>``; a one-line UserError for a name outside :data:`NAME_RE` or a folder that
        resolves outside the root (e.g. a symlink)."""
        return confined(self.root, self.root / check_name(scene, "scene.name"), "scene folder")

    def stage_dir(self, scene: str, stage: str) -> Path:
        return confined(self.root, self.scene_dir(scene) / check_name(stage, "stage"), "stage folder")

    def key_dir(self, scene: str, stage: str, key: str) -> Path:
        return confined(self.root, self.stage_dir(scene, stage) / check_name(key, "key"), "artifact folder")

    def check(self, scene: str, stage: str, key: str, verify: str | None = None) -> tuple[Artifact | None, str | None]:
        """(the intact artifact, None), (None, one line naming its problem) or (None, None) when there is
        no directory under the key's name. Changes nothing (``status`` uses it)."""
        if not key:
            return None, None
        p = self.key_dir(scene, stage, key)
        if not p.is_dir():
            return None, None
        try:
            art = Artifact(p)
            problem = art.problem(verify or self.verify, self.small_bytes)
        except UserError as e:  # unreadable manifest
            return None, f"{p / MANIFEST}: {e}"
        except OSError as e:  # an unreadable file below the artifact
            return None, f"{p}: {e.strerror or e}"
        return (art, None) if problem is None else (None, problem)

    def get(self, scene: str, stage: str, key: str, verify: str | None = None) -> Artifact | None:
        """The complete, intact artifact for ``key``, or None.

        A directory under the key's name that is incomplete or damaged is moved aside
        (:meth:`quarantine`) and None is returned, so the caller recomputes it.
        """
        art, problem = self.check(scene, stage, key, verify)
        if problem is not None:
            self.quarantine(self.key_dir(scene, stage, key), problem)
        return art

    def quarantine(self, path: Path, problem: str) -> Path | None:
        """Move a damaged artifact aside as ``<key>.corrupt-<UTC time>`` and log one line.

        Returns the new path, or None when the store is read-only (the artifact stays, and
        a later write of the key fails with a one-line error).
        """
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
        dest = path.with_name(f"{path.name}.corrupt-{stamp}")
        try:
            os.replace(path, dest)
        except FileNotFoundError:  # another process moved it first
            return None
        except OSError as e:
            log.warning("damaged artifact %s (%s); cannot move it aside: %s", path, problem, e.strerror or e)
            return None
        log.warning("damaged artifact moved aside to %s: %s; recomputing", dest.name, problem)
        return dest

    def lock(self, scene: str, stage: str, key: str, timeout: float = -1) -> FileLock:
        d = self.stage_dir(scene, stage)
        d.mkdir(parents=True, exist_ok=True)
        return FileLock(str(d / f"{check_name(key, 'key')}.lock"), timeout=timeout)

    def begin(self, scene: str, stage: str, key: str) -> ArtifactWriter:
        """Start writing ``key``; the caller holds its lock, so older tmp dirs of this key are garbage."""
        final = self.key_dir(scene, stage, key)
        for old in final.parent.glob(f"{key}.tmp-*"):
            shutil.rmtree(old, ignore_errors=True)
        return ArtifactWriter(final)

    def commit(self, writer: ArtifactWriter, manifest: dict) -> Artifact:
        """List and hash every file, write the manifest last, fsync it, and rename the directory into place.

        On any error the tmp directory is removed and the error re-raised.
        """
        try:
            (writer.path / WRITER_INFO).unlink(missing_ok=True)
            files = {}
            for f in sorted(writer.path.rglob("*")):
                if not f.is_file():
                    continue
                rel = f.relative_to(writer.path).as_posix()
                size = f.stat().st_size
                rec = writer.hashes.get(rel)
                digest = rec[1] if rec is not None and rec[0] == size else file_hash(f)  # hashed while written?
                files[rel] = {"size": size, "xxh3": digest}
            manifest = dict(manifest)
            manifest["attrs"] = _jsonable({**manifest.get("attrs", {}), **writer.attrs})
            manifest["manifest_version"] = MANIFEST_VERSION
            manifest["files"] = files
            manifest["size_bytes"] = int(sum(f["size"] for f in files.values()))
            mpath = writer.path / MANIFEST
            with open(mpath, "w") as fh:
                json.dump(_jsonable(manifest), fh, indent=2, sort_keys=True)
                fh.flush()
                os.fsync(fh.fileno())
            if writer.final.exists():  # a stale, incomplete directory under the final name
                shutil.rmtree(writer.final)
            os.replace(writer.path, writer.final)
        except BaseException:
            self.abort(writer)
            raise
        return Artifact(writer.final)

    def abort(self, writer: ArtifactWriter, settle_s: float = 0.2, tries: int = 25) -> None:
        """Remove the writer's tmp dir. zarr writes chunks from worker threads that may still finish
        after the error that stopped the stage, so the removal repeats until the dir stays gone."""
        for _ in range(tries):
            shutil.rmtree(writer.path, ignore_errors=True)
            time.sleep(settle_s)
            if not writer.path.exists():
                return

    # ------------------------------------------------------------------ listing
    def complete(self, scene: str, stage: str) -> list[Artifact]:
        d = self.stage_dir(scene, stage)
        if not d.is_dir():
            return []
        arts = []
        for p in d.iterdir():
            if p.is_dir() and NAME_RE.fullmatch(p.name) and (p / MANIFEST).is_file():
                try:
                    arts.append(Artifact(p))
                except UserError:  # unreadable manifest: a leftover (see leftovers), not an artifact
                    continue
        return sorted(arts, key=lambda a: str(a.manifest.get("end_time", "")))

    def latest_path(self, scene: str) -> Path:
        return self.scene_dir(scene) / "latest.json"

    def read_latest(self, scene: str) -> dict[str, str]:
        p = self.latest_path(scene)
        try:
            keys = json.loads(p.read_text()).get("keys", {})
        except (OSError, ValueError, AttributeError):  # unreadable, not JSON, not an object
            return {}
        return keys if isinstance(keys, dict) else {}

    def write_latest(self, scene: str, keys: dict[str, str]) -> None:
        p = self.latest_path(scene)
        p.parent.mkdir(parents=True, exist_ok=True)
        keys = {**self.read_latest(scene), **keys}
        tmp = p.with_name(f"latest.json.tmp-{uuid.uuid4().hex[:8]}")
        try:
            tmp.write_text(json.dumps({"keys": keys}, indent=2, sort_keys=True))
            os.replace(tmp, p)
        finally:
            tmp.unlink(missing_ok=True)

    def _scenes(self, scene: str | None) -> list[str]:
        """The given scene (its name checked), or every scene folder under the root: names of
        :data:`NAME_RE` only, so ``_hydra`` and anything foreign is never walked."""
        if scene is not None:
            return [check_name(scene, "scene.name")]
        if self.root.is_dir():
            return sorted(p.name for p in self.root.iterdir()
                          if p.is_dir() and not p.is_symlink() and NAME_RE.fullmatch(p.name))
        return []

    def _stage_dirs(self, sc: str) -> list[Path]:
        base = self.scene_dir(sc)
        if not base.is_dir():
            return []
        return sorted(p for p in base.iterdir() if p.is_dir() and not p.is_symlink() and NAME_RE.fullmatch(p.name))

    def leftovers(self, scene: str | None = None, verify: bool = False) -> list[dict]:
        """Everything under the scene(s) that the store created and that is not a complete artifact,
        one dict per directory. Only the store's own names are considered (:data:`KEY_RE`,
        :data:`TMP_RE`, :data:`CORRUPT_RE`); any other file or folder is foreign and never listed.

        ``kind``: ``writing`` (a tmp dir whose key lock a live process holds; ``pid``, ``host``,
        ``start_time`` of the writer), ``tmp`` (a tmp dir nobody writes: left by a killed run),
        ``corrupt`` (a damaged artifact moved aside), ``incomplete`` (a key directory without a
        manifest) or ``damaged`` (a key directory whose manifest is unreadable or not a JSON object,
        or with ``verify`` one that fails :meth:`Artifact.problem`; ``problem`` says why). Changes
        nothing: a lock file that does not exist is not created.
        """
        rows: list[dict] = []
        for sc in self._scenes(scene):
            for sd in self._stage_dirs(sc):
                for p in sorted(sd.iterdir()):
                    if not p.is_dir() or p.is_symlink():
                        continue
                    row = {"scene": sc, "stage": sd.name, "path": p}
                    if m := TMP_RE.fullmatch(p.name):
                        lock = sd / f"{m.group(1)}.lock"
                        row["kind"] = "tmp"
                        if lock.exists():
                            try:
                                with FileLock(str(lock), timeout=0):
                                    pass
                            except Timeout:  # a live writer holds it
                                row["kind"] = "writing"
                                try:
                                    info = json.loads((p / WRITER_INFO).read_text())
                                    row.update(info if isinstance(info, dict) else {})
                                except (OSError, ValueError):
                                    pass
                            except OSError:  # read-only store: cannot take the lock to find out
                                pass
                    elif CORRUPT_RE.fullmatch(p.name):
                        row["kind"] = "corrupt"
                    elif KEY_RE.fullmatch(p.name):
                        if not (p / MANIFEST).is_file():
                            row["kind"] = "incomplete"
                        else:
                            try:
                                art = Artifact(p)  # an unreadable or non-object manifest raises
                                problem = art.problem(self.verify, self.small_bytes) if verify else None
                            except UserError as e:
                                problem = str(e)
                            except OSError as e:
                                problem = f"{p}: {e.strerror or e}"
                            if problem is None:
                                continue
                            row.update(kind="damaged", problem=problem)
                    else:
                        continue  # not a name the store creates: leave it alone
                    row["size_bytes"] = dir_size(p)
                    rows.append(row)
        return rows

    def removable(self, scene: str | None = None, unreferenced: bool = False) -> list[dict]:
        """What :meth:`clean` would remove (the dry run): :meth:`leftovers` (verified) but live writes,
        plus with ``unreferenced`` the complete artifacts ``latest.json`` does not reference (kind
        ``unreferenced``)."""
        rows = [r for r in self.leftovers(scene, verify=True) if r["kind"] != "writing"]
        if unreferenced:
            seen = {r["path"] for r in rows}
            for sc in self._scenes(scene):
                latest = self.read_latest(sc)
                for sd in self._stage_dirs(sc):
                    for p in sorted(sd.iterdir()):
                        if (p.is_dir() and not p.is_symlink() and KEY_RE.fullmatch(p.name) and p not in seen
                                and (p / MANIFEST).is_file() and latest.get(sd.name) != p.name):
                            rows.append({"scene": sc, "stage": sd.name, "path": p, "kind": "unreferenced",
                                         "size_bytes": dir_size(p)})
        return rows

    def clean(self, scene: str | None = None, unreferenced: bool = False,
              report: Callable[[dict], None] | None = None, dry_run: bool = False) -> list[Path]:
        """Remove what :meth:`removable` lists: tmp directories no live writer holds, damaged artifacts
        (moved aside or not), key directories without a manifest, and optionally complete artifacts
        that ``latest.json`` does not reference. Nothing else: only the store's own names, only inside
        the root. ``report(row)`` is called for each directory before it is removed; ``dry_run``
        removes nothing. Returns the removed (or, dry, the removable) paths."""
        check_root(self.root)
        removed: list[Path] = []
        failed: list[OSError] = []

        def rmtree(p: Path) -> bool:
            errors: list[OSError] = []
            shutil.rmtree(p, onerror=lambda fn, path, exc: errors.append(exc[1]))
            if errors and p.exists():
                failed.append(errors[0])
                return False
            return True

        for row in self.removable(scene, unreferenced):
            p = confined(self.root, row["path"], "folder to remove")
            if dry_run:
                if report:
                    report(row)
                removed.append(p)
                continue
            key_lock = p.parent / f"{TMP_RE.fullmatch(p.name).group(1)}.lock" if row["kind"] == "tmp" else None
            if key_lock is not None and key_lock.exists():  # re-check under the lock: a writer may have started since
                try:
                    with FileLock(str(key_lock), timeout=0):
                        if report:
                            report(row)
                        if not rmtree(p):
                            continue
                except Timeout:
                    continue
                except OSError as e:  # the lock file cannot be made: a read-only store
                    failed.append(e)
                    continue
            else:  # no lock file: no writer ever held it (a writer takes the lock before it makes its tmp dir),
                if report:  # and a new writer starts in a new tmp dir, so nothing is made on a full disk
                    report(row)
                if not rmtree(p):
                    continue
            removed.append(p)
        if failed:
            e = failed[0]
            from pipeline.errors import describe

            raise OSError(e.errno, f"could not remove {len(failed)} of {len(failed) + len(removed)} "
                                   f"director{'y' if len(failed) + len(removed) == 1 else 'ies'} ({describe(e)}); "
                                   f"is the artifact store writable?")
        return removed


def open_artifact(scene: str, stage: str, key: str | None = None, root: str | Path = "artifacts") -> Artifact:
    """Open a complete artifact for notebooks: ``key``, else the latest run's, else the newest complete one."""
    store = Store(root)
    if key is None:
        key = store.read_latest(scene).get(stage)
        if key is not None and store.get(scene, stage, key) is None:
            key = None
    if key is not None:
        art = store.get(scene, stage, key)
        if art is None:
            raise UserError(f"no complete artifact {root}/{scene}/{stage}/{key}; run `make localize SCENE={scene}` first")
        return art
    arts = store.complete(scene, stage)
    if not arts:
        raise UserError(f"no complete {stage} artifact for scene {scene!r} under {root}; run `make localize SCENE={scene}` first")
    return arts[-1]
