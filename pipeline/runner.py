"""Stage graph, content-keyed caching, inter-process locking and the run loop.

A stage module (``stages/<name>.py``) exposes ``SPEC: StageSpec`` and
``run(ctx: StageContext) -> dict``, optionally ``preflight(cfg)`` (config
validation and cheap checks, run for every stage of the target's closure
before any stage computes) and ``external_files(cfg) -> list[Path]`` (files
or folders it reads from outside the artifact store). Its artifact key is the
first 16 hex digits of sha256 over canonical JSON of ``{stage, version,
config, upstream[, external]}`` where ``config`` is the declared config groups
without non-semantic keys, ``upstream`` maps each input stage to its key and
``external`` is the :func:`fingerprint` of its external files. Same inputs,
same key.

A stage reads its upstream only through the store (``ctx.inputs``): the
artifact a stage hands to its downstream is the one read back from disk, so
a run that computes everything in one process and a run that finds the
upstream cached see the same bytes; torch's deterministic algorithms are on
(``runtime.deterministic``) so that the same bytes give the same result. Any exception inside a stage removes its
tmp dir; if an input then fails full verification it is moved aside and
recomputed and the stage retried, otherwise the error is raised as
:class:`~pipeline.errors.StageError` (one line; the CLI exits 3).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import logging
import os
import platform
import socket
import subprocess
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Mapping

import psutil
from omegaconf import DictConfig, OmegaConf

import pipeline
from pipeline.config import CONF_DIR, NON_SEMANTIC_GROUPS, REPO_ROOT, resolve_path, semantic
from pipeline.errors import StageError, StageFailed, UserError
from pipeline.store import Artifact, ArtifactWriter, Store, check_root

log = logging.getLogger("pipeline")

#: every stage, in an order compatible with the graph
STAGE_NAMES = ("explore", "goals", "perceive", "reconstruct", "memory", "vlmaps", "localize", "score", "navigate",
               "score_nav")


@dataclass(frozen=True)
class StageSpec:
    name: str
    version: int
    inputs: tuple[str, ...] = ()
    config: tuple[str, ...] = ()
    #: dotted keys inside the declared groups that do not change this stage's output
    ignore: tuple[str, ...] = ()


@dataclass
class StageContext:
    """What a stage sees: its config groups (+ runtime, paths), its inputs, its writer."""

    scene: str
    cfg: DictConfig
    inputs: Mapping[str, Artifact]
    out: ArtifactWriter
    key: str
    progress: bool = True


@dataclass
class Stage:
    spec: StageSpec
    run: Callable[[StageContext], dict | None]
    #: optional cheap check of the config (e.g. model weights on disk), run before any stage computes
    preflight: Callable[[DictConfig], None] | None = None
    #: optional: files / folders the stage reads from outside the store; their fingerprint enters the key
    external_files: Callable[[DictConfig], list[Path]] | None = None


def load_registry(names: tuple[str, ...] = STAGE_NAMES) -> dict[str, Stage]:
    """Import ``stages.<name>`` for every stage name."""
    reg = {}
    for n in names:
        mod = importlib.import_module(f"stages.{n}")
        reg[n] = Stage(mod.SPEC, mod.run, getattr(mod, "preflight", None), getattr(mod, "external_files", None))
    return reg


def _runtime(cfg: DictConfig, name: str, default: Any) -> Any:
    rt = cfg.get("runtime") or {}
    return rt.get(name, default)


def store_for(cfg: DictConfig) -> Store:
    """The artifact store of ``cfg`` with its verification settings (``runtime.verify*``)."""
    return Store(resolve_path(cfg.paths.artifacts), verify=str(_runtime(cfg, "verify", "small")),
                 small_bytes=int(_runtime(cfg, "verify_small_bytes", 1 << 20)))


def fingerprint(paths: list[Path], hash_bytes: int) -> list[dict]:
    """Fingerprint of external input files: per file its resolved path, size in bytes, modification
    time (ns) and, for files up to ``hash_bytes``, an xxh3-64 content hash. Folders are walked
    (every file below them, sorted); a missing path is recorded as missing."""
    from pipeline.store import file_hash

    out: list[dict] = []
    for p in paths:
        p = Path(p).resolve()
        files = sorted(f for f in p.rglob("*") if f.is_file()) if p.is_dir() else [p]
        if not files:
            out.append({"path": str(p), "missing": True})
        for f in files:
            try:
                st = f.stat()
            except OSError:
                out.append({"path": str(f), "missing": True})
                continue
            row = {"path": str(f), "size": st.st_size, "mtime_ns": st.st_mtime_ns}
            if st.st_size <= hash_bytes:
                row["xxh3"] = file_hash(f)
            out.append(row)
    return out


def external_fingerprint(stage: Stage, cfg: DictConfig) -> list[dict] | None:
    """The :func:`fingerprint` of the stage's external files, or None for a stage that reads none."""
    if stage.external_files is None:
        return None
    paths = stage.external_files(cfg)
    if not paths:
        return None
    return fingerprint(paths, int(_runtime(cfg, "fingerprint_hash_bytes", 1 << 18)))


def upstream_order(registry: Mapping[str, Stage], target: str) -> list[str]:
    """The target and everything it depends on, dependencies first."""
    if target not in registry:
        raise UserError(f"unknown stage {target!r}; choose one of: {', '.join(registry)}")
    order: list[str] = []
    visiting: set[str] = set()

    def visit(n: str) -> None:
        if n in order:
            return
        if n in visiting:
            raise RuntimeError(f"stage graph has a cycle through {n}")
        visiting.add(n)
        for u in registry[n].spec.inputs:
            if u not in registry:
                raise RuntimeError(f"stage {n} depends on unknown stage {u}")
            visit(u)
        visiting.discard(n)
        order.append(n)

    visit(target)
    return order


def stage_config(cfg: DictConfig, spec: StageSpec) -> dict:
    """The semantic config of a stage: its declared groups without non-semantic or ignored keys."""
    out = {g: semantic(cfg[g]) for g in spec.config}
    for dotted in spec.ignore:
        *parents, leaf = dotted.split(".")
        node = out
        for k in parents:
            node = node.get(k, {}) if isinstance(node, dict) else {}
        if isinstance(node, dict):
            node.pop(leaf, None)
    return out


def compute_key(spec: StageSpec, cfg: DictConfig, upstream: Mapping[str, str],
                external: list[dict] | None = None, numerics: dict | None = None) -> str:
    """The artifact key; ``external`` (a :func:`fingerprint`) enters the payload only when given.
    ``numerics`` (default: this process's :func:`pipeline.numerics.fingerprint`: pinned instruction-set
    levels, library versions, machine) always does, so artifacts made under other numerics never mix."""
    from pipeline.numerics import fingerprint as numerics_fingerprint

    payload = {"stage": spec.name, "version": spec.version, "config": stage_config(cfg, spec),
               "upstream": {k: upstream[k] for k in sorted(upstream)},
               "numerics": numerics if numerics is not None else numerics_fingerprint()}
    if external:
        payload["external"] = external
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def compute_keys(registry: Mapping[str, Stage], cfg: DictConfig, target: str) -> dict[str, str]:
    keys: dict[str, str] = {}
    for n in upstream_order(registry, target):
        spec = registry[n].spec
        keys[n] = compute_key(spec, cfg, {u: keys[u] for u in spec.inputs}, external_fingerprint(registry[n], cfg))
    return keys


def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "-C", str(REPO_ROOT), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "-C", str(REPO_ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5)
        return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "") if out.returncode == 0 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


class _PeakMemory:
    """Samples this process tree's RSS in a thread; ``peak`` in bytes."""

    def __init__(self, interval: float = 0.2):
        self.interval, self.peak, self._stop = interval, 0, threading.Event()
        self._proc = psutil.Process()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _rss(self) -> int:
        rss = self._proc.memory_info().rss
        for c in self._proc.children(recursive=True):
            try:
                rss += c.memory_info().rss
            except psutil.Error:
                pass
        return rss

    def _loop(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, self._rss())
            self._stop.wait(self.interval)

    def __enter__(self) -> "_PeakMemory":
        self.peak = self._rss()
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self._rss())


def _stage_cfg(cfg: DictConfig, spec: StageSpec) -> DictConfig:
    groups = list(spec.config) + sorted(NON_SEMANTIC_GROUPS)
    sub = OmegaConf.create({g: OmegaConf.to_container(cfg[g], resolve=True) for g in groups})
    OmegaConf.set_readonly(sub, True)
    return sub


class _DamagedInput(Exception):
    """An input artifact of a failing stage failed full verification (it has been moved aside)."""


def _execute(store: Store, stage: Stage, cfg: DictConfig, scene: str, key: str,
             inputs: dict[str, Artifact], external: list[dict] | None = None) -> Artifact:
    spec = stage.spec
    writer = store.begin(scene, spec.name, key)
    ctx = StageContext(scene=scene, cfg=_stage_cfg(cfg, spec), inputs=inputs, out=writer, key=key,
                       progress=bool(cfg.runtime.progress))
    start = datetime.now(timezone.utc)
    t0, cpu0 = time.perf_counter(), psutil.Process().cpu_times()
    try:
        with _PeakMemory() as mem:
            summary = stage.run(ctx) or {}
    except BaseException as e:
        store.abort(writer)
        if not isinstance(e, Exception):  # KeyboardInterrupt, SystemExit: pass through untouched
            raise
        damaged = [n for n, a in inputs.items() if _damaged(store, a)]
        if damaged:
            raise _DamagedInput(", ".join(damaged)) from e
        if isinstance(e, UserError):
            raise
        if isinstance(e, StageFailed):
            raise StageError(spec.name, str(e)) from e
        raise StageError.from_exception(spec.name, e) from e
    cpu1 = psutil.Process().cpu_times()
    manifest = {
        "key": key, "stage": spec.name, "version": spec.version, "scene": scene,
        "config": stage_config(cfg, spec), "upstream": {u: inputs[u].key for u in spec.inputs},
        "start_time": start.isoformat(), "end_time": datetime.now(timezone.utc).isoformat(),
        "wall_seconds": round(time.perf_counter() - t0, 3),
        "cpu_seconds": round((cpu1.user - cpu0.user) + (cpu1.system - cpu0.system), 3),
        "peak_rss_bytes": int(mem.peak),
        "package_version": pipeline.__version__, "git_commit": _git_commit(),
        "host": socket.gethostname(), "platform": platform.platform(),
        "torch_threads": _torch_threads(),
        "numerics": _numerics(),
        "summary": summary,
    }
    if external:
        manifest["external"] = external
    try:
        return store.commit(writer, manifest)
    except OSError as e:
        raise StageError.from_exception(spec.name, e) from e


def _numerics() -> dict:
    from pipeline.numerics import fingerprint

    return fingerprint()


def _torch_threads() -> int | None:
    import sys

    torch = sys.modules.get("torch")
    return int(torch.get_num_threads()) if torch is not None else None


def _damaged(store: Store, art: Artifact) -> bool:
    """Full verification of an input after its reader failed; a damaged one is moved aside."""
    try:
        problem = art.problem("full", store.small_bytes)
    except OSError as e:
        problem = f"{art.path}: {e}"
    if problem is None:
        return False
    store.quarantine(art.path, problem)
    return True


#: how often one run recomputes damaged inputs before giving up
MAX_REPAIRS = 2


def run_target(cfg: DictConfig, stage: str | None = None, registry: Mapping[str, Stage] | None = None,
               report: Callable[[str], None] | None = None) -> dict[str, Artifact]:
    """Run ``stage`` (default ``cfg.stage``) and its upstream, reusing cached artifacts.

    Every stage's ``preflight`` (config validation, weights on disk) runs before any stage
    computes. Two processes asking for the same key serialise on the key's lock: the second
    waits and then reuses what the first wrote. A cached artifact that fails verification is
    moved aside and recomputed. Returns the artifact of every stage in the target's closure.
    """
    registry = registry if registry is not None else load_registry()
    target = stage or cfg.stage
    report = report or log.info
    scene = str(cfg.scene.name)
    store = store_for(cfg)
    check_root(store.root)
    store.scene_dir(scene)  # a one-line UserError for an unsafe scene.name, before any work
    check_config_values(cfg)
    configure_determinism(cfg)
    order = upstream_order(registry, target)
    from pipeline.numerics import late_pins

    for problem in late_pins():
        log.warning("numerics pin not in effect: %s; keys record the numerics in use (pipeline/numerics.py)", problem)
    for n in order:
        if registry[n].preflight is not None:
            registry[n].preflight(cfg)
    for attempt in range(MAX_REPAIRS + 1):
        try:
            arts = _run_order(store, registry, order, cfg, scene, report)
            break
        except _DamagedInput as e:
            if attempt == MAX_REPAIRS:
                raise StageError(str(e), "inputs stay damaged after recomputing them; check the disk") from e
            report(f"damaged input ({e}) moved aside - recomputing")
    try:
        store.write_latest(scene, {n: a.key for n, a in arts.items()})
    except OSError as e:
        log.warning("could not update %s (%s); the run itself is complete", store.latest_path(scene), e.strerror or e)
    return arts


def check_config_values(cfg: DictConfig) -> None:
    """One-line UserError for a NaN anywhere in the config (no setting means "not a number")."""
    def walk(node: Any, path: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, f"{path}.{k}" if path else str(k))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                walk(v, f"{path}[{i}]")
        elif isinstance(node, float) and node != node:
            raise UserError(f"{path}=nan is not a number; give a finite value")

    groups = {k: cfg[k] for k in cfg if k not in ("hydra",)} if OmegaConf.is_config(cfg) else dict(cfg)
    try:
        plain = {k: OmegaConf.to_container(v, resolve=True) if OmegaConf.is_config(v) else v for k, v in groups.items()}
    except Exception:  # an interpolation that does not resolve: left to the stage that reads it
        return
    walk(plain, "")


def _run_order(store: Store, registry: Mapping[str, Stage], order: list[str], cfg: DictConfig, scene: str,
               report: Callable[[str], None]) -> dict[str, Artifact]:
    arts: dict[str, Artifact] = {}
    for n in order:
        st = registry[n]
        external = external_fingerprint(st, cfg)
        key = compute_key(st.spec, cfg, {u: arts[u].key for u in st.spec.inputs}, external)
        art = store.get(scene, n, key)
        if art is not None:
            report(f"[{n}] cached {key} (computed in {art.manifest.get('wall_seconds', 0):.1f}s) - reused")
        else:
            try:
                lock = store.lock(scene, n, key)
                got = _try_acquire(lock)
            except OSError as e:
                raise StageError.from_exception(n, e, "cannot take the key's lock (is the artifact store writable?)") from e
            if not got:
                report(f"[{n}] {key} is being computed by another process - waiting")
                lock.acquire()
            try:
                art = store.get(scene, n, key)
                if art is not None:
                    report(f"[{n}] cached {key} (computed by another process) - reused")
                else:
                    report(f"[{n}] computing {key}")
                    try:
                        art = _execute(store, st, cfg, scene, key, {u: arts[u] for u in st.spec.inputs}, external)
                    except OSError as e:  # begin(): creating the tmp dir
                        raise StageError.from_exception(n, e) from e
                    report(f"[{n}] done {key} in {art.manifest['wall_seconds']:.1f}s")
            finally:
                lock.release()
        arts[n] = art
    return arts


def _try_acquire(lock) -> bool:
    from filelock import Timeout

    try:
        lock.acquire(timeout=0)
        return True
    except Timeout:
        return False


def status(cfg: DictConfig, registry: Mapping[str, Stage] | None = None) -> tuple[list[dict], list[dict]]:
    """(per stage of the scene's graph: key, cached (True, False or "damaged"), size, wall time; leftovers
    of the scene: damaged artifacts moved aside, tmp dirs of killed runs, writes in progress with their
    pid and host). Read-only: a damaged artifact is reported, not moved aside (runs and ``clean`` do that)."""
    registry = registry if registry is not None else load_registry()
    target = cfg.stage
    store = store_for(cfg)
    check_root(store.root)
    scene = str(cfg.scene.name)
    if scene != "all":
        store.scene_dir(scene)  # a one-line UserError for an unsafe scene.name
    rows = []
    for n, key in compute_keys(registry, cfg, target).items():
        art, problem = store.check(scene, n, key) if scene != "all" else (None, None)  # changes nothing
        rows.append({"stage": n, "key": key, "cached": "damaged" if problem else art is not None, "problem": problem,
                     "size_mb": round(art.manifest.get("size_bytes", 0) / 1e6, 2) if art else None,
                     "wall_s": art.manifest.get("wall_seconds") if art else None,
                     "peak_rss_mb": round(art.manifest.get("peak_rss_bytes", 0) / 1e6) if art else None})
    return rows, store.leftovers(None if scene == "all" else scene)


def compose(overrides: list[str] | None = None, config_name: str = "config") -> DictConfig:
    """The resolved config for ``overrides`` (Hydra's compose API; for tests, notebooks and scripts)."""
    from hydra import compose as hcompose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    import pipeline.config  # noqa: F401  (registers the schema)

    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = hcompose(config_name=config_name, overrides=list(overrides or []))
    return cfg


def configure_determinism(cfg: DictConfig) -> None:
    """``runtime.deterministic``: torch's deterministic algorithms (warn-only for ops that have none)."""
    if bool(_runtime(cfg, "deterministic", True)):
        import torch

        torch.use_deterministic_algorithms(True, warn_only=True)


def configure_threads(cfg: DictConfig) -> None:
    n = int(cfg.runtime.torch_threads)
    if n > 0:
        import torch

        torch.set_num_threads(n)
        os.environ.setdefault("OMP_NUM_THREADS", str(n))
