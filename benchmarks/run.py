"""``make bench``: run every benchmarks/bench_*.py and assemble their ``RESULTS.md``.

Each module exposes ``main(quick: bool = False, results_dir: Path | None = None) -> str`` (a markdown
section) and writes ``<results_dir>/<name>.json``. ``python -m benchmarks.run only=raster,recon quick=true``
runs a subset or the quick variants. Everything goes to ``<artifact root>/studies/bench/`` (``results/``
and ``RESULTS.md``, laid out as ``benchmarks/``) unless ``out=DIR``; ``publish=true`` updates the tracked
``benchmarks/results/`` and ``benchmarks/RESULTS.md`` (:func:`pipeline.studies.bench_out`).
"""

from __future__ import annotations

import importlib
import sys
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
# the shared helpers live in the library (pipeline/eval/results.py); re-exported here for the bench modules
from pipeline.eval.results import ORDER, machine, write_results  # noqa: E402,F401
from pipeline.errors import UserError  # noqa: E402
from pipeline.studies import answer_help, bench_out  # noqa: E402


#: bench modules with their own command line (``python -m benchmarks.bench_<name>``), not run by ``make bench``
STANDALONE = ("query_inputs",)


USAGE = """usage: python -m benchmarks.run [only=raster,recon] [quick=true] [out=DIR | publish=true]   (make bench ARGS='...')

Runs every benchmarks/bench_*.py and assembles their RESULTS.md (results/<name>.json beside it).

options:
  only=a,b         these benchmarks only
  quick=true       the quick variants (smoke runs)
  out=DIR          write DIR/results/*.json and DIR/RESULTS.md (default: <artifact root>/studies/bench/)
  publish=true     write into benchmarks/ itself (the tracked results; = out=benchmarks)
"""


def main(argv: list[str]) -> int:
    if answer_help(argv, USAGE):
        return 0
    opts = dict(a.split("=", 1) for a in argv if "=" in a)
    quick = opts.get("quick", "false").lower() == "true"
    names = opts["only"].split(",") if "only" in opts else [
        n for n in ORDER if (HERE / f"bench_{n}.py").exists()] + sorted(
        p.stem[6:] for p in HERE.glob("bench_*.py") if p.stem[6:] not in ORDER and p.stem[6:] not in STANDALONE)
    try:
        dest = bench_out(opts)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    results = dest.path / "results"
    results.mkdir(parents=True, exist_ok=True)
    sections, failed = {}, []
    for n in names:
        print(f"== bench {n}", flush=True)
        t0 = time.perf_counter()
        try:
            sections[n] = importlib.import_module(f"benchmarks.bench_{n}").main(quick=quick, results_dir=results)
        except Exception:
            traceback.print_exc()
            failed.append(n)
            sections[n] = f"## {n}\n\nFAILED (see the `make bench` log).\n"
        print(f"== bench {n}: {time.perf_counter() - t0:.0f}s", flush=True)
    write_results(sections, quick, bench_dir=dest.path)
    print(f"written: {dest.path / 'RESULTS.md'} (and {results}/*.json){' [published]' if dest.publish else ''}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
