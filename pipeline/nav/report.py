"""report.md of ``score_nav``."""

from __future__ import annotations

import numpy as np
import pandas as pd


def _f(v) -> str:
    return "-" if v is None or (isinstance(v, float) and np.isnan(v)) else f"{v:.1f}"


def rules_text(success_m: float = 1.0, strict_m: float = 0.25, lenient_m: float = 1.0) -> str:
    """The three success rules of pipeline/nav/score.py in one sentence (radii in metres)."""
    return (f"primary: STOP within {success_m:g} m geodesic of the target's footprint (LagMemo); strict: STOP within "
            f"{strict_m:g} m geodesic of a view point (GOAT-Bench); lenient: any stop, forced ones at the step limit "
            f"too, within {lenient_m:g} m geodesic of a view point (the earlier rule)")


def format_nav_table(agg: pd.DataFrame, gt: dict | None = None) -> str:
    """Markdown: one row per method; SR (primary) / SPL per modality and overall (percent), then all-modality
    SR under the strict and lenient rules and the share of subtasks ended by STOP."""
    gt = gt or {}
    head = ("| method | object SR / SPL | text SR / SPL | image SR / SPL | all SR / SPL | all SR strict | "
            "all SR lenient | STOP issued | n |")
    lines = [head, "|" + "---|" * 9]
    for m in dict.fromkeys(agg["method"]):
        a = agg[agg["method"] == m].set_index("modality")
        cells = [f"{_f(a.loc[k, 'sr'])} / {_f(a.loc[k, 'spl'])}" for k in ("object", "text", "image", "average")]
        mark = " (reads ground truth)" if gt.get(m) else ""
        extra = [_f(a.loc["average", c]) if c in a.columns else "-" for c in ("sr_strict", "sr_lenient", "stopped")]
        lines.append(f"| {m}{mark} | " + " | ".join(cells + extra) + f" | {int(a.loc['average', 'n'])} |")
    return "\n".join(lines)


def nav_report(scene: str, agg, fails, gt: dict, nav_attrs: dict, info: dict, pictures: list[str],
               radii: tuple[float, float, float] = (1.0, 0.25, 1.0)) -> str:
    """report.md; ``radii`` = (nav.success_m, success_strict_m, success_lenient_m)."""
    marked = [m for m, v in (gt or {}).items() if v]
    lines = [f"# Navigation: scene {scene}", "",
             f"Success rules ({rules_text(*radii)}). SR without a qualifier and SPL = S x d0 / max(d0, path) use the primary "
             "rule. Percent.", ""]
    if marked:
        lines += [f"Ceilings that read ground truth (the goals' true instance positions as candidates): "
                  f"{', '.join(marked)}; not methods.", ""]
    starts = nav_attrs.get("start_poses") or {}
    if starts:
        lines += [f"Episode start poses (x, z, yaw; seeded, the same for every method; nav.start_seed="
                  f"{nav_attrs.get('start_seed')}): " + "; ".join(f"episode {e}: ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.0f})"
                                                               for e, p in starts.items()), ""]
    lines += ["## SR / SPL (%)", "", format_nav_table(agg, gt), "",
             "## Failure types (% of subtasks)", "", "| method | memory indexing | verification | navigation |",
             "|---|---|---|---|"]
    for m in dict.fromkeys(fails["method"]):
        f = fails[fails["method"] == m].set_index("failure")
        lines.append(f"| {m} | " + " | ".join(f"{f.loc[t, 'percent']:.1f} ({int(f.loc[t, 'count'])})"
                                               for t in ("memory_indexing", "verification", "navigation")) + " |")
    lines += ["", "Failure type of a primary miss, first rule that applies: memory indexing, verification, navigation "
              "(a forced stop at the step limit is a navigation failure unless one of the first two applies)."]
    lines += ["", "## Timing", ""]
    for m, t in (nav_attrs.get("timing") or {}).items():
        lines.append(f"- {m}: {t.get('steps')} steps in {t.get('seconds')} s ({t.get('ms_per_step')} ms/step; planner "
                     f"median {t.get('plan_ms_median')} ms, p95 {t.get('plan_ms_p95')} ms, {t.get('n_fmm')} FMM fields)")
    if info.get("view_point_fallback"):
        lines += ["", f"Instances with no visible view point (navigable cells within 1 m used): {info['view_point_fallback']}"]
    if pictures:
        lines += ["", "## Pictures", ""] + [f"![{p}]({p})" for p in pictures]
    return "\n".join(lines) + "\n"
