"""report.md of ``score_nav``."""

from __future__ import annotations

import numpy as np
import pandas as pd


def _f(v) -> str:
    return "-" if v is None or (isinstance(v, float) and np.isnan(v)) else f"{v:.1f}"


def format_nav_table(agg: pd.DataFrame, gt: dict | None = None) -> str:
    """Markdown: one row per method; SR / SPL per modality and overall (percent), SR at 0.25 m."""
    gt = gt or {}
    head = "| method | object SR / SPL | text SR / SPL | image SR / SPL | all SR / SPL | all SR (0.25 m) | n |"
    lines = [head, "|" + "---|" * 7]
    for m in dict.fromkeys(agg["method"]):
        a = agg[agg["method"] == m].set_index("modality")
        cells = [f"{_f(a.loc[k, 'sr'])} / {_f(a.loc[k, 'spl'])}" for k in ("object", "text", "image", "average")]
        mark = " (reads ground truth)" if gt.get(m) else ""
        lines.append(f"| {m}{mark} | " + " | ".join(cells) + f" | {_f(a.loc['average', 'sr_strict'])} | {int(a.loc['average', 'n'])} |")
    return "\n".join(lines)


def nav_report(scene: str, agg, fails, gt: dict, nav_attrs: dict, info: dict, pictures: list[str]) -> str:
    lines = [f"# Navigation: scene {scene}", "",
             "Success: stop within 1.0 m geodesic of the nearest view point of a target instance (0.25 m also "
             "shown); SPL = S x d0 / max(d0, path). Percent.", "", "## SR / SPL (%)", "", format_nav_table(agg, gt), "",
             "## Failure types (% of subtasks)", "", "| method | memory indexing | verification | navigation |",
             "|---|---|---|---|"]
    for m in dict.fromkeys(fails["method"]):
        f = fails[fails["method"] == m].set_index("failure")
        lines.append(f"| {m} | " + " | ".join(f"{f.loc[t, 'percent']:.1f} ({int(f.loc[t, 'count'])})"
                                               for t in ("memory_indexing", "verification", "navigation")) + " |")
    lines += ["", "## Timing", ""]
    for m, t in (nav_attrs.get("timing") or {}).items():
        lines.append(f"- {m}: {t.get('steps')} steps in {t.get('seconds')} s ({t.get('ms_per_step')} ms/step; planner "
                     f"median {t.get('plan_ms_median')} ms, p95 {t.get('plan_ms_p95')} ms, {t.get('n_fmm')} FMM fields)")
    if info.get("view_point_fallback"):
        lines += ["", f"Instances with no visible view point (navigable cells within 1 m used): {info['view_point_fallback']}"]
    if pictures:
        lines += ["", "## Pictures", ""] + [f"![{p}]({p})" for p in pictures]
    return "\n".join(lines) + "\n"
