"""The structured config schema, composed from one dataclass per domain.

Each domain package owns its schema (``pipeline/<domain>/config.py``); this
module assembles them, registers the result in Hydra's ConfigStore as
``base_config`` (``conf/config.yaml`` lists it first in its defaults), and
defines which keys are non-semantic (never part of an artifact key).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from pipeline.baselines.config import BaselineConfig
from pipeline.eval.config import EvalConfig, LocalizeConfig
from pipeline.memory.config import MemoryConfig
from pipeline.perception.config import PerceptionConfig
from pipeline.splat.config import ReconConfig
from pipeline.world.config import ExploreConfig, SceneConfig

REPO_ROOT = Path(__file__).resolve().parent.parent
CONF_DIR = REPO_ROOT / "conf"

#: groups that never enter a key, and key names that never enter a key at any depth
NON_SEMANTIC_GROUPS = frozenset({"runtime", "paths"})
NON_SEMANTIC_KEYS = frozenset({"device", "workers", "num_workers", "log_level", "progress", "debug"})


@dataclass
class RuntimeConfig:
    """Non-semantic run settings: changing them never recomputes anything."""

    device: str = "auto"      # auto | cpu | cuda
    workers: int = 2
    torch_threads: int = 0    # 0 = torch's default
    progress: bool = True     # tqdm bars
    debug: bool = False       # full tracebacks for user errors
    log_level: str = "INFO"


@dataclass
class PathsConfig:
    """Non-semantic locations. Relative paths are taken from the repository root."""

    artifacts: str = "${oc.env:LAGMEMO_ARTIFACTS,artifacts}"
    goat_core: str = "${oc.env:GOAT_CORE_DIR,data/goat-core}"
    shared: str = "${oc.env:LAGMEMO_SHARED,../shared}"


@dataclass
class CleanConfig:
    unreferenced: bool = False  # also remove complete artifacts the latest run does not use


@dataclass
class Config:
    stage: str = "score"      # the target stage; its upstream runs first
    command: str = "run"      # run | status | clean
    scene: SceneConfig = field(default_factory=SceneConfig)
    explore: ExploreConfig = field(default_factory=ExploreConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    recon: ReconConfig = field(default_factory=ReconConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    localize: LocalizeConfig = field(default_factory=LocalizeConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    paths: PathsConfig = field(default_factory=PathsConfig)
    clean: CleanConfig = field(default_factory=CleanConfig)


def register() -> None:
    ConfigStore.instance().store(name="base_config", node=Config)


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
