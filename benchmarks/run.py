"""``make bench``: run every benchmarks/bench_*.py and assemble benchmarks/RESULTS.md.

Each module exposes ``main(quick: bool = False) -> str`` (a markdown section) and writes
``benchmarks/results/<name>.json``. ``python -m benchmarks.run only=raster,recon quick=true``
runs a subset or the quick variants.
"""

from __future__ import annotations

import importlib
import json
import platform
import subprocess
import sys
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path

import psutil

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
ORDER = ["world", "perception", "raster", "recon", "memory", "eval", "heldout", "evaluation", "tune", "pipeline"]


def machine() -> str:
    try:
        import torch

        tv = torch.__version__
        threads = torch.get_num_threads()
    except ImportError:
        tv, threads = "-", "-"
    commit = subprocess.run(["git", "-C", str(HERE.parent), "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    return (f"{platform.processor() or platform.machine()}, {psutil.cpu_count(logical=True)} logical cores, "
            f"{psutil.virtual_memory().total / 2**30:.0f} GiB RAM, Python {platform.python_version()}, "
            f"torch {tv} ({threads} threads), commit {commit}, {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC")


def main(argv: list[str]) -> int:
    opts = dict(a.split("=", 1) for a in argv if "=" in a)
    quick = opts.get("quick", "false").lower() == "true"
    names = opts["only"].split(",") if "only" in opts else [
        n for n in ORDER if (HERE / f"bench_{n}.py").exists()] + sorted(
        p.stem[6:] for p in HERE.glob("bench_*.py") if p.stem[6:] not in ORDER)
    RESULTS.mkdir(exist_ok=True)
    sections, failed = {}, []
    for n in names:
        print(f"== bench {n}", flush=True)
        t0 = time.perf_counter()
        try:
            sections[n] = importlib.import_module(f"benchmarks.bench_{n}").main(quick=quick)
        except Exception:
            traceback.print_exc()
            failed.append(n)
            sections[n] = f"## {n}\n\nFAILED (see the `make bench` log).\n"
        print(f"== bench {n}: {time.perf_counter() - t0:.0f}s", flush=True)
    write_results(sections, quick)
    return 1 if failed else 0


def write_results(sections: dict, quick: bool = False, keep_header: bool = False) -> None:
    """Merge ``sections`` (name -> markdown) into results/sections.json and rewrite RESULTS.md
    (also called by `make evaluate` / `make tune` with ``keep_header``: the "Last run on" line stays
    that of the last `make bench`; their sections state their own machine)."""
    sec_file = RESULTS / "sections.json"
    old = json.loads(sec_file.read_text()) if sec_file.exists() else {}
    old.update(sections)     # keep sections of benchmarks not run this time
    sec_file.write_text(json.dumps(old, indent=1))
    body = "\n\n".join(old[n] for n in ORDER + sorted(set(old) - set(ORDER)) if n in old)
    for abl in sorted(RESULTS.glob("ablation_*.md")):  # written by `make ablate`
        body += f"\n\n## Ablation (`make ablate`, {abl.stem[9:]})\n\n" + abl.read_text()
    header = f"Last run on: {machine()}{' (quick mode)' if quick else ''}."
    if keep_header and (HERE / "RESULTS.md").exists():
        header = next((ln for ln in (HERE / "RESULTS.md").read_text().splitlines() if ln.startswith("Last run on:")),
                      header)
    (HERE / "RESULTS.md").write_text(
        f"# Benchmark results\n\nProduced by `make bench` (`python -m benchmarks.run`).\n\n{header}\n\n{body}\n")
    print(f"wrote {HERE / 'RESULTS.md'}")


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
