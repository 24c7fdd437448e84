"""The structured config schema, composed from one dataclass per domain.

Each domain package owns its schema (``pipeline/<domain>/config.py``); this
module assembles them, registers the result in Hydra's ConfigStore as
``base_config`` (``conf/config.yaml`` lists it first in its defaults), and
defines which keys are non-semantic (never part of an artifact key).
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from pipeline.baselines.config import BaselineConfig
from pipeline.eval.config import EvalConfig, LocalizeConfig
from pipeline.memory.config import MemoryConfig
from pipeline.nav.config import NavConfig
from pipeline.perception.config import PerceptionConfig
from pipeline.splat.config import ReconConfig
from pipeline.world.config import ExploreConfig, SceneConfig
from pipeline.viewer.config import ViewConfig

REPO_ROOT = Path(__file__).resolve().parent.parent
CONF_DIR = REPO_ROOT / "conf"

#: groups that never enter a key, and key names that never enter a key at any depth
NON_SEMANTIC_GROUPS = frozenset({"runtime", "paths"})
NON_SEMANTIC_KEYS = frozenset({"device", "workers", "num_workers", "log_level", "progress", "debug"})


@dataclass
class RuntimeConfig:
    """Non-semantic run settings: changing them never recomputes anything."""

    device: str = "auto"      # auto | cpu | cuda
    workers: int = 2          # worker processes of the navigate stage (unless nav.workers is set)
    torch_threads: int = 0    # 0 = torch's default
    #: torch.use_deterministic_algorithms for every stage: without it the CPU backward of advanced
    #: indexing (index_put_ with accumulate, e.g. the gradient of features[idx] in the memory's
    #: feature learning) sums in a thread-timing-dependent order, so one key gave two results
    #: (seen on the tiny house, dev seed 0); measured cost on that op: within timing noise
    deterministic: bool = True
    progress: bool = True     # tqdm bars
    debug: bool = False       # full tracebacks for every error
    log_level: str = "INFO"   # DEBUG | INFO | WARNING | ERROR
    #: how a cached artifact is checked before use: every file's size always, plus the xxh3 hash of
    #: files up to verify_small_bytes ("small") or of every file ("full"); zarr chunks also carry
    #: a crc32c checksum checked on every read. Measured on the demo house (dev seed 0; explore +
    #: perceive cached, 1838 files, 12.5 MB; loaded 2-core machine): 0.34 s small, 0.36 s full,
    #: per-file open/stat dominates, so "full" would do too; "small" bounds the cost on big stores.
    verify: str = "small"
    verify_small_bytes: int = 1048576   # (see verify)
    #: external input files (GOAT-Core recordings, query folders, weights) up to this size enter
    #: the key with a content hash, larger ones with size and mtime only; changing it changes keys
    fingerprint_hash_bytes: int = 262144


@dataclass
class PathsConfig:
    """Non-semantic locations. Relative paths are taken from the repository root."""

    artifacts: str = "${oc.env:LAGMEMO_ARTIFACTS,artifacts}"   # the artifact root (cache); studies write under <root>/studies
    goat_core: str = "${oc.env:GOAT_CORE_DIR,data/goat-core}"  # downloaded GOAT-Core recordings
    shared: str = "${oc.env:LAGMEMO_SHARED,../shared}"         # shared data (GOAT-Core query files)


@dataclass
class CleanConfig:
    unreferenced: bool = False  # also remove complete artifacts the latest run does not use
    dry_run: bool = False       # list what would be removed, remove nothing


@dataclass
class Config:
    stage: str = "score"      # the target stage; its upstream runs first
    command: str = "run"      # run | status | clean | view
    scene: SceneConfig = field(default_factory=SceneConfig)
    explore: ExploreConfig = field(default_factory=ExploreConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    recon: ReconConfig = field(default_factory=ReconConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    localize: LocalizeConfig = field(default_factory=LocalizeConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    nav: NavConfig = field(default_factory=NavConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    paths: PathsConfig = field(default_factory=PathsConfig)
    clean: CleanConfig = field(default_factory=CleanConfig)
    view: ViewConfig = field(default_factory=ViewConfig)   # the browser viewer (pipeline/viewer/)


def register() -> None:
    ConfigStore.instance().store(name="base_config", node=Config)
    if not OmegaConf.has_resolver("lagmemo_hydra_dir"):
        OmegaConf.register_new_resolver("lagmemo_hydra_dir", hydra_dir, use_cache=True)
    if not OmegaConf.has_resolver("lagmemo_help"):
        OmegaConf.register_new_resolver("lagmemo_help", _help_text)


def _help_text() -> str:
    """``python -m pipeline --help`` (conf/config.yaml ``hydra.help.template``; :mod:`pipeline.catalog`)."""
    from pipeline.catalog import help_text

    return help_text()


#: one id per process: start time (UTC, microseconds) and pid, so two runs never share a Hydra run dir
_RUN_ID = f"{datetime.now(timezone.utc):%Y-%m-%d/%H-%M-%S-%f}-{os.getpid()}"


#: bytes a Hydra output folder must take before a run uses it: Hydra writes its .hydra/*.yaml (about 14 kB
#: for the default config) and the log file before the task starts, so a probe of 4x that catches a full disk
HYDRA_PROBE_BYTES = 65536

#: the Hydra output base chosen by the command line (:func:`choose_hydra_base`) before Hydra starts:
#: unset (the resolver decides), a folder, or None (no Hydra outputs at all: every candidate is full or read-only)
_HYDRA_BASE: dict = {}


def _temp_hydra_base() -> Path:
    return Path(tempfile.gettempdir()) / "lagmemo-hydra"


def hydra_dir(artifacts: str, kind: str = "runs") -> str:
    """``<artifacts>/_hydra/<kind>/<date>/<time>-<pid>``; under the system temp dir instead when the
    artifact root is read-only (a read-only store still serves cached runs). The command line decides
    first (:func:`choose_hydra_base`: a full disk too); with no usable folder at all the run folder is an
    existing one (the working directory) in which Hydra writes nothing (``hydra.output_subdir=null`` and
    console-only logging, :func:`hydra_outputs_off`)."""
    if "base" in _HYDRA_BASE:
        base = _HYDRA_BASE["base"]
        return os.getcwd() if base is None else str(Path(base) / kind / _RUN_ID)
    root = resolve_path(artifacts)
    probe = root
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    base = root / "_hydra" if os.access(probe, os.W_OK) else _temp_hydra_base()
    return str(base / kind / _RUN_ID)


def _probe_dir(d: Path, nbytes: int) -> bool:
    """True if folder ``d`` can be created and take ``nbytes`` (written, fsynced, removed); on failure the
    folders this probe created are removed again."""
    made: list[Path] = []
    probe = d / f".lagmemo-probe-{os.getpid()}"
    try:
        for p in [*reversed(d.parents), d]:
            if not p.exists():
                p.mkdir()
                made.append(p)
        with open(probe, "wb") as fh:
            fh.write(b"\0" * nbytes)
            fh.flush()
            os.fsync(fh.fileno())
        return True
    except OSError:
        for p in [probe, *reversed(made)]:
            try:
                p.rmdir() if p is not probe else p.unlink()
            except OSError:
                pass
        return False
    finally:
        try:
            probe.unlink()
        except OSError:
            pass


def choose_hydra_base(root: Path, kind: str = "runs", nbytes: int = HYDRA_PROBE_BYTES) -> Path | None:
    """Where this process's Hydra run folder goes, decided before Hydra creates anything: ``<root>/_hydra``
    when its run folder can be made and take ``nbytes``, else the system temp dir's ``lagmemo-hydra``, else
    None (full or read-only everywhere: no Hydra outputs). Recorded for :func:`hydra_dir`."""
    base: Path | None = None
    for cand in (Path(root) / "_hydra", _temp_hydra_base()):
        if _probe_dir(cand / kind / _RUN_ID, nbytes):
            base = cand
            break
    _HYDRA_BASE["base"] = base
    return base


def hydra_outputs_off() -> bool:
    """True when :func:`choose_hydra_base` found no folder for Hydra's outputs (nothing is written)."""
    return "base" in _HYDRA_BASE and _HYDRA_BASE["base"] is None


register()


def resolve_path(p: str | os.PathLike) -> Path:
    """A configured path: absolute as given, relative ones from the repository root."""
    p = Path(os.path.expanduser(str(p)))
    return p if p.is_absolute() else (REPO_ROOT / p).resolve()


def semantic(node: Any) -> Any:
    """Plain-container copy of a config subtree without non-semantic keys (recursively)."""
    if OmegaConf.is_config(node):
        node = OmegaConf.to_container(node, resolve=True)
    if isinstance(node, dict):
        return {k: semantic(v) for k, v in sorted(node.items()) if k not in NON_SEMANTIC_KEYS}
    if isinstance(node, (list, tuple)):
        return [semantic(v) for v in node]
    return node
