"""Held-out house: LagMemo vs VLMaps on a procedural house the memory settings were not chosen on.

The memory's codebook size and association views were chosen on the demo house's scores
(docs/memory.md, "Codebook size and association views"), so the demo comparison is not held out.
This benchmark runs the same pipeline on another house (``scene.seed=1``, a separate artifact
directory ``demo_seed1``) with the default memory and with the paper's codebook setting
(ablation variant ``paper-codebook``), and reports top-5 success per modality for LagMemo and
VLMaps. Quick mode: the tiny house with every ``fast`` profile.
"""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.studies import bench_results

ROOT = Path(__file__).resolve().parents[1]
HELDOUT = ["scene=demo", "scene.seed=1", "scene.name=demo_seed1"]


def markdown(rows: list[dict], overrides: list[str]) -> str:
    from pipeline.eval.ablate import fmt_cell

    out = ["## Held-out house", "",
           f"Overrides `{' '.join(overrides)}`: a procedural house never used to choose settings. "
           "Top-5 success (%) within 1.5 m on the ground plane.", "",
           "| Variant | Method | Object | Text | Image | Average | n |", "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['variant']} | {r['method']} | {fmt_cell(r['object'])} | {fmt_cell(r['text'])} | {fmt_cell(r['image'])} | "
                   f"{fmt_cell(r['average'])} | {r['n']} |")
    return "\n".join(out) + "\n"


def main(quick: bool = False, results_dir: Path | None = None) -> str:
    from pipeline import runner
    from pipeline.eval.ablate import VARIANTS, ablation_rows

    if quick:
        from benchmarks.bench_eval import fast_overrides
        overrides = fast_overrides("tiny") + ["scene.seed=1", "scene.name=tiny_seed1"]
    else:
        overrides = HELDOUT
    runner.configure_threads(runner.compose(overrides))
    rows = ablation_rows(overrides + ["runtime.progress=false"],
                         variants={"full": VARIANTS["full"], "paper-codebook": VARIANTS["paper-codebook"]})
    out_dir = bench_results(results_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "heldout.json").write_text(json.dumps({"overrides": overrides, "quick": quick, "rows": rows}, indent=2))
    return markdown(rows, overrides)
