"""Command-line overrides checked before Hydra composes anything: every bad one is one line, exit 2.

Hydra's own composition errors are several lines and exit 1, and Hydra accepts ``+key=value`` for a
key the schema does not have (a typo that silently changes an artifact key). :func:`check_overrides`
runs first (``python -m pipeline``) and raises a one-line :class:`~pipeline.errors.UserError` for

* an override Hydra cannot parse;
* a config group option that does not exist (``scene=doesnotexist``, ``memory=fsat``): the allowed
  options and the nearest one;
* a key the structured schema (:class:`pipeline.config.Config`) does not have, with or without
  ``+`` / ``++`` (``foo=1``, ``+memory.codebook.k1_typo=5``): the nearest valid key (difflib);
* a value the schema's type refuses (``memory.codebook.k1=abc``), every value of a sweep included;
* an unsafe ``scene.name`` (it names a folder under the artifact root, :data:`pipeline.store.NAME_RE`);
* ``memory.codebook.k1`` / ``k2`` on the default memory without ``memory.codebook.sizing``: the default
  sizes the codebook from the scene (``sizing=auto``) and would ignore them.

``hydra.*`` and ``hydra/*`` overrides are left to Hydra. Whatever else Hydra would still refuse is
caught by :func:`trial_compose` (single runs) and reported as one line too.
"""

from __future__ import annotations

import difflib
from functools import lru_cache
from pathlib import Path

from pipeline.errors import UserError

#: flags that take the next argument as their value
_FLAGS_WITH_VALUE = {"--cfg", "-c", "--package", "-p", "--config-path", "-cp", "--config-name", "-cn",
                     "--config-dir", "-cd", "--experimental-rerun"}
#: flags after which Hydra prints help or information instead of running: no check
_INFO_FLAGS = {"--help", "-h", "--hydra-help", "--version", "--shell-completion", "-sc", "--info", "-i"}
_MULTIRUN = {"-m", "--multirun"}


def override_args(argv: list[str]) -> tuple[list[str], bool, bool]:
    """(the override arguments of ``argv``, multirun?, an info flag present?)."""
    out, multirun, info, skip = [], False, False, False
    for a in argv:
        if skip:
            skip = False
            continue
        if a in _MULTIRUN:
            multirun = True
        elif a in _INFO_FLAGS or a.split("=", 1)[0] in _INFO_FLAGS:
            info = True
        elif a in _FLAGS_WITH_VALUE:
            skip = True
        elif a.startswith("-") and not a.startswith("~"):
            continue  # --flag=value
        else:
            out.append(a)
    return out, multirun, info


@lru_cache(maxsize=1)
def _schema():
    from omegaconf import OmegaConf

    from pipeline.config import Config

    return OmegaConf.structured(Config)


@lru_cache(maxsize=1)
def schema_keys() -> frozenset[str]:
    """Every dotted key of the schema, inner nodes included (``memory``, ``memory.codebook``, ``memory.codebook.k1``)."""
    from omegaconf import DictConfig

    keys: set[str] = set()

    def walk(node, prefix: str) -> None:
        for k in node.keys():
            dotted = f"{prefix}{k}"
            keys.add(dotted)
            child = node._get_node(k)
            if isinstance(child, DictConfig):
                walk(child, dotted + ".")

    walk(_schema(), "")
    return frozenset(keys)


@lru_cache(maxsize=1)
def _list_keys() -> frozenset[str]:
    """The schema's list-valued keys (``scene.goals.modality_weights``): their elements may be addressed."""
    from omegaconf import ListConfig, OmegaConf

    return frozenset(k for k in schema_keys() if isinstance(OmegaConf.select(_schema(), k), ListConfig))


def group_options(group: str) -> list[str] | None:
    """The options of config group ``group`` (``conf/<group>/*.yaml``), None if it is not a group."""
    from pipeline.config import CONF_DIR

    d = Path(CONF_DIR) / group
    if not d.is_dir():
        return None
    return sorted(p.stem for p in d.glob("*.yaml"))


def _nearest(word: str, choices) -> str:
    """``; did you mean X?`` for the closest choice (difflib), or for a key written without its group."""
    close = difflib.get_close_matches(word, sorted(choices), n=1, cutoff=0.6)
    if not close:
        close = sorted((c for c in choices if c.endswith("." + word)), key=len)[:1]
    return f"; did you mean {close[0]}?" if close else ""


def _values(ov) -> list:
    return list(ov.sweep_iterator()) if ov.is_sweep_override() else [ov.value()]


def check_override(arg: str) -> None:
    """One-line UserError if the override ``arg`` would fail in Hydra or names an unknown key (see module)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.override_parser.types import OverrideType
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        (ov,) = OverridesParser.create().parse_overrides([arg])
    except HydraException as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise UserError(f"cannot parse the override {arg!r}: {first}; write key=value (quote values with spaces)") from None
    key = ov.key_or_group
    if key == "hydra" or key.startswith(("hydra.", "hydra/")):
        return
    options = group_options(key) if "." not in key else None
    if options is not None:  # a config group: scene=tiny, memory=fast, perception/train=tinyvlm
        if ov.type == OverrideType.DEL:
            return
        for v in _values(ov):
            if str(v) not in options:
                raise UserError(f"{key}={v}: there is no conf/{key}/{v}.yaml; choose one of {', '.join(options)}"
                                f"{_nearest(str(v), options)}")
        return
    if "/" in key:
        raise UserError(f"{arg}: {key} is not a config group (the groups are the folders under conf/)")
    keys = schema_keys()
    if key not in keys:
        parent = key.rsplit(".", 1)[0]
        if "." in key and parent in _list_keys():  # an element of a list-valued key
            return
        how = " (a leading + adds a key, but the schema has no such key)" if ov.type in (
            OverrideType.ADD, OverrideType.FORCE_ADD) else ""
        hint = _nearest(key, keys) or "; `python -m pipeline --cfg job` lists every key"
        raise UserError(f"unknown config key {key!r} in {arg!r}{how}{hint}")
    if ov.type == OverrideType.DEL:
        return
    for v in _values(ov):
        probe = _schema().copy()
        try:
            OmegaConf.update(probe, key, v, merge=True)
        except (OmegaConfBaseException, ValueError, TypeError) as e:
            first = " ".join(str(e).strip().splitlines()[0].split()) if str(e).strip() else type(e).__name__
            raise UserError(f"{key}={v!r}: {first}") from None
    for v in _values(ov):
        if isinstance(v, float) and v != v:
            raise UserError(f"{key}=nan is not a number; give a finite value")
    if key == "scene.name":
        from pipeline.store import check_name

        for v in _values(ov):
            check_name(str(v), "scene.name")


def check_overrides(args: list[str]) -> None:
    """:func:`check_override` for each override argument, in order (the first problem is raised), then the
    rules that read several overrides together (:func:`check_codebook_sizing`)."""
    for a in args:
        check_override(a)
    check_codebook_sizing(args)


def check_codebook_sizing(args: list[str]) -> None:
    """Refuse ``memory.codebook.k1`` / ``k2`` that the default memory (``sizing=auto``) would silently ignore:
    they need ``memory.codebook.sizing=fixed`` (or a ``memory=`` option or a ``profile=``, which set their own sizing)."""
    keys = {a.lstrip("+~").split("=", 1)[0] for a in args if "=" in a}
    sizes = sorted(k for k in keys if k in ("memory.codebook.k1", "memory.codebook.k2"))
    if sizes and "memory.codebook.sizing" not in keys and "memory" not in keys and "profile" not in keys:
        from pipeline.memory.config import CodebookConfig

        if CodebookConfig().sizing == "auto":
            raise UserError(f"{' / '.join(sizes)} only apply with memory.codebook.sizing=fixed; the default "
                            "memory.codebook.sizing=auto sizes the codebook from the scene: add "
                            "memory.codebook.sizing=fixed")


def trial_compose(args: list[str]):
    """Compose the config once with Hydra's compose API and return it; any composition error becomes one line."""
    from pipeline.runner import compose

    try:
        return compose(args)
    except UserError:
        raise
    except Exception as e:  # Hydra's ConfigCompositionException, OmegaConf errors, a missing file
        msg = str(e).strip()
        lines = [ln.strip() for ln in msg.splitlines() if ln.strip()]
        cause = e.__cause__
        detail = f" ({' '.join(str(cause).split()[:40])})" if cause is not None and str(cause).strip() else ""
        raise UserError(f"the config does not compose: {lines[0] if lines else type(e).__name__}{detail}") from None
