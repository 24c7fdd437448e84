"""``python -m pipeline [status|clean] [hydra overrides]``: the Hydra app behind the Makefile.

* ``python -m pipeline stage=reconstruct scene=demo`` runs a stage and its upstream.
* ``python -m pipeline status scene=demo`` lists each stage's key, cached or not, size, time.
* ``python -m pipeline clean [clean.unreferenced=true]`` removes incomplete tmp directories
  (and, optionally, artifacts the latest run does not reference).
* ``python -m pipeline view scene=demo [view.port=8080]`` serves the browser viewer (pipeline/viewer/).
* ``python -m pipeline -m memory.codebook.sizing=fixed memory.codebook.k1=32,64,96`` sweeps (Hydra multirun).
"""

from __future__ import annotations

import sys

COMMANDS = {"run", "status", "clean", "view"}


def main() -> None:
    argv = sys.argv[1:]
    if argv and argv[0] in COMMANDS:
        sys.argv = [sys.argv[0], *argv[1:], f"command={argv[0]}"]
    preflight_overrides(sys.argv[1:])
    from pipeline.cli import app

    app()


def preflight_overrides(argv: list[str]) -> None:
    """Every bad override is one line and exit 2 before Hydra composes or creates anything
    (:mod:`pipeline.overrides`); a single run is also composed once to catch the rest."""
    from pipeline.errors import UserError
    from pipeline.overrides import check_overrides, override_args, trial_compose

    args, multirun, info = override_args(argv)
    if info:
        return
    try:
        check_overrides(args)
        if not multirun:
            trial_compose(args)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
