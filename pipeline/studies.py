"""Where studies and benchmarks write, and the command-line helpers the dev-house studies share.

A study (``make evaluate``, ``evaluate-nav``, ``tune``, ``tune-nav``, ``diagnose``, ``calibrate-verify``,
``study-verify``, ``ablate``) or a benchmark run (``make bench``) writes under the artifact root's
``studies/`` folder by default, so running one never changes the tracked reference results in
``benchmarks/results/``. Updating the references is an explicit step:

* ``publish=true`` writes into ``benchmarks/results/`` and merges the study's markdown section into
  ``benchmarks/RESULTS.md`` (``benchmarks/results/sections.json``);
* ``out=benchmarks/results`` is the same as ``publish=true``;
* ``out=DIR`` writes into ``DIR`` (relative paths from the repository root) and publishes nothing.

:func:`study_out` resolves these options into an :class:`OutDir`. ``make bench`` writes a whole folder laid
out as ``benchmarks/`` (``results/<name>.json`` and ``RESULTS.md``): ``<artifact root>/studies/bench`` by
default, ``out=DIR`` elsewhere, ``publish=true`` (or ``out=benchmarks``) into ``benchmarks/`` itself
(:func:`bench_out`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from pipeline.errors import UserError

REPO = Path(__file__).resolve().parent.parent
#: the benchmark folder and its tracked reference results
BENCH_DIR = REPO / "benchmarks"
RESULTS_DIR = BENCH_DIR / "results"
#: the folder under the artifact root that unpublished study outputs go to
STUDIES = "studies"
#: the output options every study command line takes
OUT_OPTS = ("out", "publish")

_TRUE, _FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")


@dataclass(frozen=True)
class OutDir:
    """A study's output folder; ``publish``: it is ``benchmarks/results`` (the tracked references), and
    the study also merges its section into ``benchmarks/RESULTS.md``."""

    path: Path
    publish: bool


def flag(value: str | bool, name: str) -> bool:
    """A ``key=true|false`` command-line value; anything else is a one-line UserError."""
    if isinstance(value, bool):
        return value
    v = str(value).strip().lower()
    if v in _TRUE:
        return True
    if v in _FALSE:
        return False
    raise UserError(f"{name}={value!r}: give {name}=true or {name}=false")


def default_artifacts() -> Path:
    """The artifact root of the default config (``paths.artifacts``: ``LAGMEMO_ARTIFACTS`` or ``artifacts/``),
    for commands that compose no config (``make bench``)."""
    from omegaconf import OmegaConf

    from pipeline.config import PathsConfig, resolve_path

    return resolve_path(OmegaConf.structured(PathsConfig).artifacts)


def study_out(opts: Mapping[str, str], artifacts: str | os.PathLike, sub: str = "") -> OutDir:
    """The output folder of a study from its ``out=`` / ``publish=`` options (module doc):
    ``<artifacts>/studies[/<sub>]`` unless ``out=DIR`` or ``publish=true`` say otherwise."""
    from pipeline.config import resolve_path

    publish = flag(opts.get("publish", "false"), "publish")
    if "out" in opts:
        if not str(opts["out"]).strip():
            raise UserError("out= is empty: give out=DIR (or leave it out: the artifact root's studies/ folder)")
        path = resolve_path(opts["out"])
        is_ref = path == RESULTS_DIR.resolve()
        if publish and not is_ref:
            raise UserError(f"publish=true writes into {RESULTS_DIR.relative_to(REPO)}; it cannot be combined with "
                            f"out={opts['out']}")
        return OutDir(path, is_ref)
    if publish:
        return OutDir(RESULTS_DIR, True)
    base = resolve_path(artifacts) / STUDIES
    return OutDir(base / sub if sub else base, False)


def bench_out(opts: Mapping[str, str], artifacts: str | os.PathLike | None = None) -> OutDir:
    """The folder ``make bench`` writes (``results/<name>.json``, ``RESULTS.md``; module doc):
    ``<artifacts>/studies/bench`` unless ``out=DIR`` or ``publish=true`` (``benchmarks/``) say otherwise."""
    from pipeline.config import resolve_path

    publish = flag(opts.get("publish", "false"), "publish")
    if "out" in opts:
        path = resolve_path(opts["out"])
        if publish and path != BENCH_DIR.resolve():
            raise UserError(f"publish=true writes into benchmarks/; it cannot be combined with out={opts['out']}")
        return OutDir(path, path == BENCH_DIR.resolve())
    if publish:
        return OutDir(BENCH_DIR, True)
    root = resolve_path(artifacts) if artifacts is not None else default_artifacts()
    return OutDir(root / STUDIES / "bench", False)


def bench_results(out: str | os.PathLike | None = None) -> Path:
    """The ``results/`` folder one benchmark module writes its JSON into: ``out`` when given (``make bench``
    passes its own), else that of the default :func:`bench_out` (a module run on its own publishes nothing)."""
    return Path(out) if out is not None else bench_out({}).path / "results"


#: the flags that make a command line print its usage and exit 0
HELP_FLAGS = ("-h", "--help")

#: the output options' lines of every study's usage
OUT_USAGE = """  out=DIR          write there (default: <artifact root>/studies/)
  publish=true     write into benchmarks/results/ and update benchmarks/RESULTS.md (= out=benchmarks/results)"""


def answer_help(argv: list[str], usage: str) -> bool:
    """Print ``usage`` and return True when ``argv`` asks for help (``-h`` / ``--help``)."""
    if any(a in HELP_FLAGS for a in argv):
        print(usage.strip("\n"))
        return True
    return False


def split_opts(argv: list[str], names: tuple[str, ...]) -> tuple[dict, list[str]]:
    """(``{key: value}`` of the ``key=value`` arguments whose key is in ``names``, the other arguments)."""
    opts = {a.split("=", 1)[0]: a.split("=", 1)[1] for a in argv if "=" in a and a.split("=", 1)[0] in names}
    rest = [a for a in argv if not ("=" in a and a.split("=", 1)[0] in names)]
    return opts, rest


def json_safe(x):
    """JSON-safe copy of ``x``: NaN / inf -> None, numpy scalars -> Python."""
    import numpy as np

    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    return x


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename (a reader never sees half a file)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_json(path: Path, obj) -> None:
    write_text(path, json.dumps(json_safe(obj), indent=1, allow_nan=False))


def dev_study_args(argv: list[str], cli_opts: tuple, where: str) -> tuple[dict, list, str, list[int]]:
    """(the study's own ``key=value`` options, the config overrides, the scene, the dev house seeds) of a
    dev-house study's command line: ``houses=`` (default: the study houses of ``conf/tune/lagmemo.yaml``
    for its scene, else the scene's own seed), refused unless every house is a dev seed."""
    from pipeline import runner
    from pipeline.eval.tune import load_study
    from pipeline.world.splits import check_split

    opts = {a.split("=", 1)[0]: a.split("=", 1)[1] for a in argv if a.split("=", 1)[0] in cli_opts}
    extra = [a for a in argv if a.split("=", 1)[0] not in cli_opts]
    st = load_study("lagmemo")
    scene = opts.get("scene", str(st["scene"]))
    try:
        if "houses" in opts:
            houses = [int(h) for h in opts["houses"].split(",") if h.strip()]
        elif scene == str(st["scene"]):
            houses = [int(h) for h in st["houses"]]
        else:
            houses = [int(runner.compose([f"scene={scene}", *extra]).scene.seed)]
    except ValueError as e:
        raise UserError(f"{where}: houses={opts.get('houses')!r} is not a comma-separated list of seeds") from e
    try:
        check_split(houses, "dev")
    except ValueError as e:
        raise UserError(f"{where}: {e}; studies run on dev houses only (houses=...)") from e
    return opts, extra, scene, houses
