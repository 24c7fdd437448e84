"""Artifact store: versioned, content-keyed stage outputs on a (possibly shared) filesystem.

Layout::

    <root>/<scene>/<stage>/<key>/            complete artifact (has manifest.json)
    <root>/<scene>/<stage>/<key>.tmp-<uuid>/ being written, or garbage from a killed run
    <root>/<scene>/<stage>/<key>.lock        inter-process lock (fcntl, works across NFS hosts)
    <root>/<scene>/latest.json               keys of the latest run of each stage

A directory is complete iff it is named ``<key>`` and holds ``manifest.json``.
Writers fill ``<key>.tmp-<uuid>/``, write the manifest last, then ``os.replace``
the directory into place, so a killed process never leaves an artifact that a
later run would take as complete.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import zarr
from filelock import FileLock, Timeout

from pipeline.errors import UserError

MANIFEST = "manifest.json"


def dir_size(path: Path) -> int:
    """Total size in bytes of the files under ``path``."""
    return sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file())


class Artifact:
    """A complete, read-only stage output."""

    def __init__(self, path: Path):
        self.path = Path(path)
        mpath = self.path / MANIFEST
        try:
            self.manifest: dict = json.loads(mpath.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise UserError(f"artifact {self.path} is unreadable ({e.__class__.__name__}); remove it or run `python -m pipeline clean`") from e
        self.key: str = self.manifest.get("key", self.path.name)
        self.stage: str = self.manifest.get("stage", self.path.parent.name)

    @property
    def attrs(self) -> dict:
        return self.manifest.get("attrs", {})

    @property
    def summary(self) -> dict:
        return self.manifest.get("summary", {})

    def _existing(self, name: str) -> Path:
        p = self.path / name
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
        try:
            return pq.read_table(p)
        except Exception as e:
            raise UserError(f"{p} is not a readable parquet table ({e}); remove the artifact and rerun") from e

    def table(self, name: str) -> pd.DataFrame:
        """``<name>.parquet`` as a pandas DataFrame."""
        return self.arrow(name).to_pandas()

    def file(self, name: str) -> Path:
        """Path of any other file in the artifact."""
        return self._existing(name)

    def __repr__(self) -> str:
        return f"Artifact({self.stage}/{self.key} at {self.path})"


class ArtifactWriter:
    """Writes one artifact into a temporary directory; :meth:`Store.commit` renames it into place."""

    def __init__(self, final: Path):
        self.final = Path(final)
        self.path = self.final.parent / f"{self.final.name}.tmp-{uuid.uuid4().hex[:12]}"
        self.path.mkdir(parents=True)
        self.attrs: dict[str, Any] = {}

    def write_arrays(self, name: str, arrays: dict[str, np.ndarray], attrs: dict | None = None,
                     chunks: dict[str, tuple] | None = None) -> Path:
        """Write ``<name>.zarr`` with one array per entry (zstd-compressed by zarr's defaults).

        Default chunking: one chunk per leading index for arrays of rank >= 3
        (frames), one chunk otherwise.
        """
        p = self.path / f"{name}.zarr"
        g = zarr.open_group(str(p), mode="w")
        for k, a in arrays.items():
            a = np.asarray(a)
            c = (chunks or {}).get(k)
            if c is None:
                c = (1,) + a.shape[1:] if a.ndim >= 3 and a.shape[0] > 0 else (a.shape if a.size else None)
            g.create_array(k, data=a, chunks=c if c else "auto")
        if attrs:
            g.attrs.update(_jsonable(attrs))
        return p

    def write_table(self, name: str, table: pd.DataFrame | pa.Table) -> Path:
        """Write ``<name>.parquet`` (zstd)."""
        if isinstance(table, pd.DataFrame):
            table = pa.Table.from_pandas(table, preserve_index=False)
        p = self.path / f"{name}.parquet"
        pq.write_table(table, p, compression="zstd")
        return p

    def file(self, name: str) -> Path:
        """Path inside the artifact for any other file (PNG, PLY, Markdown)."""
        p = self.path / name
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
    """The artifact root. All coordination between processes (and hosts) goes through files here."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    def stage_dir(self, scene: str, stage: str) -> Path:
        return self.root / scene / stage

    def get(self, scene: str, stage: str, key: str) -> Artifact | None:
        """The complete artifact for ``key``, or None."""
        p = self.stage_dir(scene, stage) / key
        return Artifact(p) if (p / MANIFEST).is_file() else None

    def lock(self, scene: str, stage: str, key: str, timeout: float = -1) -> FileLock:
        d = self.stage_dir(scene, stage)
        d.mkdir(parents=True, exist_ok=True)
        return FileLock(str(d / f"{key}.lock"), timeout=timeout)

    def begin(self, scene: str, stage: str, key: str) -> ArtifactWriter:
        """Start writing ``key``; the caller holds its lock, so older tmp dirs of this key are garbage."""
        final = self.stage_dir(scene, stage) / key
        for old in final.parent.glob(f"{key}.tmp-*"):
            shutil.rmtree(old, ignore_errors=True)
        return ArtifactWriter(final)

    def commit(self, writer: ArtifactWriter, manifest: dict) -> Artifact:
        """Write the manifest last, fsync it, and rename the directory into place."""
        manifest = dict(manifest)
        manifest["attrs"] = _jsonable({**manifest.get("attrs", {}), **writer.attrs})
        manifest["files"] = {
            str(f.relative_to(writer.path)): f.stat().st_size for f in sorted(writer.path.rglob("*")) if f.is_file()
        }
        manifest["size_bytes"] = int(sum(manifest["files"].values()))
        mpath = writer.path / MANIFEST
        with open(mpath, "w") as fh:
            json.dump(_jsonable(manifest), fh, indent=2, sort_keys=True)
            fh.flush()
            os.fsync(fh.fileno())
        if writer.final.exists():  # a stale, incomplete directory under the final name
            shutil.rmtree(writer.final)
        os.replace(writer.path, writer.final)
        return Artifact(writer.final)

    def abort(self, writer: ArtifactWriter) -> None:
        shutil.rmtree(writer.path, ignore_errors=True)

    # ------------------------------------------------------------------ listing
    def complete(self, scene: str, stage: str) -> list[Artifact]:
        d = self.stage_dir(scene, stage)
        if not d.is_dir():
            return []
        arts = [Artifact(p) for p in d.iterdir() if p.is_dir() and ".tmp-" not in p.name and (p / MANIFEST).is_file()]
        return sorted(arts, key=lambda a: a.manifest.get("end_time", ""))

    def latest_path(self, scene: str) -> Path:
        return self.root / scene / "latest.json"

    def read_latest(self, scene: str) -> dict[str, str]:
        p = self.latest_path(scene)
        try:
            return json.loads(p.read_text()).get("keys", {})
        except (OSError, json.JSONDecodeError):
            return {}

    def write_latest(self, scene: str, keys: dict[str, str]) -> None:
        p = self.latest_path(scene)
        p.parent.mkdir(parents=True, exist_ok=True)
        keys = {**self.read_latest(scene), **keys}
        tmp = p.with_name(f"latest.json.tmp-{uuid.uuid4().hex[:8]}")
        tmp.write_text(json.dumps({"keys": keys}, indent=2, sort_keys=True))
        os.replace(tmp, p)

    def clean(self, scene: str | None = None, unreferenced: bool = False) -> list[Path]:
        """Remove tmp directories no live writer holds, and optionally complete artifacts that
        ``latest.json`` does not reference. Returns the removed paths."""
        removed: list[Path] = []
        if scene:
            scenes = [scene]
        elif self.root.is_dir():
            scenes = [p.name for p in self.root.iterdir() if p.is_dir() and not p.name.startswith("_")]
        else:
            scenes = []
        for sc in scenes:
            latest = self.read_latest(sc)
            base = self.root / sc
            if not base.is_dir():
                continue
            for sd in base.iterdir():
                if not sd.is_dir():
                    continue
                for p in sorted(sd.iterdir()):
                    if p.is_dir() and ".tmp-" in p.name:
                        key = p.name.split(".tmp-")[0]
                        try:
                            with FileLock(str(sd / f"{key}.lock"), timeout=0):
                                shutil.rmtree(p, ignore_errors=True)
                                removed.append(p)
                        except Timeout:  # a live writer holds it
                            pass
                    elif p.is_dir() and not (p / MANIFEST).is_file():
                        shutil.rmtree(p, ignore_errors=True)
                        removed.append(p)
                    elif p.is_dir() and unreferenced and latest.get(sd.name) != p.name:
                        shutil.rmtree(p, ignore_errors=True)
                        removed.append(p)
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
