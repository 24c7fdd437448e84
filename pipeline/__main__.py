"""``python -m pipeline [run|status|clean|view|list] [hydra overrides]``: the Hydra app behind the Makefile.

* ``python -m pipeline stage=reconstruct scene=demo`` runs a stage and its upstream.
* ``python -m pipeline status scene=demo`` lists each stage's key, cached or not, size, time.
* ``python -m pipeline clean [clean.unreferenced=true]`` removes incomplete tmp directories
  (and, optionally, artifacts the latest run does not reference).
* ``python -m pipeline view scene=demo [view.port=8080]`` serves the browser viewer (pipeline/viewer/).
* ``python -m pipeline list`` prints the scenes, stages, methods, profiles and config groups (:mod:`pipeline.catalog`).
* ``python -m pipeline -m memory.codebook.sizing=fixed memory.codebook.k1=32,64,96`` sweeps (Hydra multirun).
* ``python -m pipeline --help``: the commands, stages, config groups and scenes (Hydra's help template).
"""

from __future__ import annotations

import sys

COMMANDS = {"run", "status", "clean", "view"}


def main() -> None:
    argv = sys.argv[1:]
    if argv and argv[0] == "list":
        if len(argv) > 1:
            print(f"error: list takes no arguments (got {' '.join(argv[1:])})", file=sys.stderr)
            sys.exit(2)
        from pipeline.catalog import listing

        print(listing(), end="")
        return
    if argv and argv[0] in COMMANDS:
        sys.argv = [sys.argv[0], *argv[1:], f"command={argv[0]}"]
    cfg = preflight_overrides(sys.argv[1:])
    if cfg is not None:
        sys.argv += prepare_outputs(cfg)
    else:
        check_sweep_root(sys.argv[1:])
    from pipeline.cli import app

    app()


def preflight_overrides(argv: list[str]):
    """Every bad override is one line and exit 2 before Hydra composes or creates anything
    (:mod:`pipeline.overrides`); a single run is also composed once to catch the rest (and its
    composed config is returned; None for a multirun or an information flag)."""
    from pipeline.errors import UserError
    from pipeline.overrides import check_overrides, override_args, trial_compose

    args, multirun, info = override_args(argv)
    if info:
        return None
    try:
        check_overrides(args)
        return None if multirun else trial_compose(args)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)


def prepare_outputs(cfg) -> list[str]:
    """Before Hydra creates its run folder and log file: the artifact root must be a folder (or one that
    can be made; else one line, exit 2), and Hydra's outputs go where they fit (``<root>/_hydra``, else the
    temp dir; a full or read-only disk everywhere: nowhere). Returns the Hydra overrides for "nowhere"."""
    from pipeline.config import choose_hydra_base, resolve_path
    from pipeline.errors import UserError
    from pipeline.store import check_root

    root = resolve_path(cfg.paths.artifacts)
    try:
        check_root(root)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    if choose_hydra_base(root) is None:
        return ["hydra.output_subdir=null", "hydra/job_logging=stdout"]
    return []


def check_sweep_root(argv: list[str]) -> None:
    """A multirun: the artifact root (composed without the swept overrides) must be a folder, else one line and
    exit 2 before Hydra creates its sweep folder under it. (Where the sweep folder goes stays Hydra's
    resolver's choice: launcher jobs in other processes resolve it again.)"""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from pipeline.config import resolve_path
    from pipeline.errors import UserError
    from pipeline.overrides import override_args
    from pipeline.runner import compose
    from pipeline.store import check_root

    args, multirun, info = override_args(argv)
    if not multirun or info:
        return
    try:
        fixed = [a for a, ov in zip(args, OverridesParser.create().parse_overrides(args)) if not ov.is_sweep_override()]
        root = resolve_path(compose(fixed).paths.artifacts)
    except Exception:  # anything Hydra refuses is Hydra's to report
        return
    try:
        check_root(root)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
