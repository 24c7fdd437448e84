"""Where results go: the machine line every report states, and the merge of report sections into
``benchmarks/results/sections.json`` / ``benchmarks/RESULTS.md``.

Library code (``make evaluate``, ``make tune``) and the benchmark scripts (``make bench``) share
these helpers; the library never imports from ``benchmarks/``.
"""

from __future__ import annotations

import json
import platform
import subprocess
from datetime import datetime, timezone
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[2]
BENCH_DIR = REPO / "benchmarks"
RESULTS_DIR = BENCH_DIR / "results"
#: section order of RESULTS.md (sections of other names follow, sorted)
ORDER = ["world", "perception", "raster", "recon", "memory", "eval", "heldout", "evaluation", "evaluation_nav", "tune", "pipeline"]


def machine() -> str:
    """One line: CPU, cores, RAM, Python, torch and its threads, the commit, the UTC time."""
    try:
        import torch

        tv = torch.__version__
        threads = torch.get_num_threads()
    except ImportError:
        tv, threads = "-", "-"
    commit = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    return (f"{platform.processor() or platform.machine()}, {psutil.cpu_count(logical=True)} logical cores, "
            f"{psutil.virtual_memory().total / 2**30:.0f} GiB RAM, Python {platform.python_version()}, "
            f"torch {tv} ({threads} threads), commit {commit}, {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC")


def write_results(sections: dict, quick: bool = False, keep_header: bool = False,
                  bench_dir: Path = BENCH_DIR) -> None:
    """Merge ``sections`` (name -> markdown) into results/sections.json and rewrite RESULTS.md
    (also called by `make evaluate` / `make tune` with ``keep_header``: the "Last run on" line stays
    that of the last `make bench`; their sections state their own machine)."""
    results = bench_dir / "results"
    results.mkdir(parents=True, exist_ok=True)
    sec_file = results / "sections.json"
    old = json.loads(sec_file.read_text()) if sec_file.exists() else {}
    old.update(sections)     # keep sections of benchmarks not run this time
    sec_file.write_text(json.dumps(old, indent=1))
    body = "\n\n".join(old[n] for n in ORDER + sorted(set(old) - set(ORDER)) if n in old)
    for abl in sorted(results.glob("ablation_*.md")):  # written by `make ablate`
        body += f"\n\n## Ablation (`make ablate`, {abl.stem[9:]})\n\n" + abl.read_text()
    header = f"Last run on: {machine()}{' (quick mode)' if quick else ''}."
    md = bench_dir / "RESULTS.md"
    if keep_header and md.exists():
        header = next((ln for ln in md.read_text().splitlines() if ln.startswith("Last run on:")), header)
    md.write_text(f"# Benchmark results\n\nProduced by `make bench` (`python -m benchmarks.run`).\n\n{header}\n\n{body}\n")
    print(f"wrote {md}")
