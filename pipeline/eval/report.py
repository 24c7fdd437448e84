"""Tables and the markdown report of the ``score`` stage (Table II style)."""

from __future__ import annotations

import math

import pandas as pd

from pipeline.eval.metrics import MODALITIES

COLUMNS = (*MODALITIES, "average")


def _pct(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}"


def _m(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.2f}"


def _pivot(df: pd.DataFrame, value: str) -> dict:
    return {(r["method"], r["modality"]): (r[value], int(r["n"])) for _, r in df.iterrows()}


def format_scores_table(df: pd.DataFrame) -> str:
    """Compact fixed-width text table of success (%) per method and modality, with goal counts.

    ``df``: scores table {method, modality, n, success, mean_best_distance_m}.
    """
    methods = list(dict.fromkeys(df["method"]))
    cell = _pivot(df, "success")
    w = max([len("method")] + [len(m) for m in methods])
    head = f"{'method':<{w}}  " + "  ".join(f"{c:>13}" for c in COLUMNS)
    lines = ["top-5 success % (n goals)", head, "-" * len(head)]
    for m in methods:
        parts = []
        for c in COLUMNS:
            v, n = cell.get((m, c), (float("nan"), 0))
            parts.append(f"{_pct(v) + ' (' + str(n) + ')':>13}")
        lines.append(f"{m:<{w}}  " + "  ".join(parts))
    return "\n".join(lines)


def markdown_table(df: pd.DataFrame, value: str = "success") -> str:
    """Markdown table: one row per method, columns Object / Text / Image / Average.

    ``value`` "success" (percent) or "mean_best_distance_m" (metres).
    """
    methods = list(dict.fromkeys(df["method"]))
    cell = _pivot(df, value)
    fmt = _pct if value == "success" else _m
    out = ["| Method | Object | Text | Image | Average |", "|---|---:|---:|---:|---:|"]
    for m in methods:
        out.append(f"| {m} | " + " | ".join(fmt(cell.get((m, c), (float('nan'), 0))[0]) for c in COLUMNS) + " |")
    return "\n".join(out)


def returned_table(df: pd.DataFrame) -> str:
    """Markdown table of what each method returns: "mean / share with fewer than top-k %" per modality."""
    methods = list(dict.fromkeys(df["method"]))
    out = ["| Method | Object | Text | Image | Average |", "|---|---:|---:|---:|---:|"]
    if "mean_predictions" not in df:
        return "\n".join(out)
    cell = {(r["method"], r["modality"]): r for _, r in df.iterrows()}
    for m in methods:
        parts = []
        for c in COLUMNS:
            r = cell.get((m, c))
            ok = r is not None and not math.isnan(float(r["mean_predictions"]))
            parts.append(f"{float(r['mean_predictions']):.2f} / {_pct(float(r['share_fewer']))}" if ok else "-")
        out.append(f"| {m} | " + " | ".join(parts) + " |")
    return "\n".join(out)


def failures_markdown(failures: pd.DataFrame, n_missed: int) -> str:
    from pipeline.eval.failures import REASONS

    if n_missed == 0:
        return "No LagMemo misses."
    out = ["| Reason | Object | Text | Image | All |", "|---|---:|---:|---:|---:|"]
    for r in REASONS:
        sub = failures[failures["reason"] == r]
        out.append(f"| {r} | " + " | ".join(str(int((sub["modality"] == m).sum())) for m in MODALITIES)
                   + f" | {len(sub)} |")
    return "\n".join(out)


def build_report(scene: str, scores: pd.DataFrame, failures: pd.DataFrame | None, meta: dict) -> str:
    """The ``report.md`` text. ``meta``: radius, top_k, n_goals, n_skipped, lagmemo_method, pngs, upstream keys."""
    n_goals = meta.get("n_goals", 0)
    lines = [
        f"# Goal localisation: scene `{scene}`",
        "",
        f"Success: any of the top-{meta.get('top_k', 5)} predictions within {meta.get('radius_m', 1.5)} m of the "
        "nearest ground-truth instance on the ground plane (x, z; height ignored).",
        f"Scored goals: {n_goals}; skipped (not scorable): {meta.get('n_skipped', 0)}.",
        "",
        "## Top-5 success rate (%)",
        "",
        markdown_table(scores, "success"),
        "",
        "## Mean distance of the best top-5 prediction (m)",
        "",
        markdown_table(scores, "mean_best_distance_m"),
        "",
        "## Predictions returned per goal",
        "",
        f"Mean number of predictions per goal / share of goals with fewer than {meta.get('top_k', 5)} (%).",
        "",
        returned_table(scores),
        "",
        "## Goal counts",
        "",
        "| Method | Object | Text | Image | Average |",
        "|---|---:|---:|---:|---:|",
    ]
    cnt = _pivot(scores, "n")
    for m in dict.fromkeys(scores["method"]):
        lines.append(f"| {m} | " + " | ".join(str(cnt.get((m, c), (0, 0))[1]) for c in COLUMNS) + " |")
    lm = meta.get("lagmemo_method")
    lines += ["", f"## Failure breakdown ({lm or 'lagmemo'} misses)", ""]
    if failures is None:
        lines.append(meta.get("failure_note", "Not available."))
    else:
        lines.append(failures_markdown(failures, meta.get("n_missed", len(failures))))
        lines += ["", "An entry holds the target when at least half of its Gaussians (and >= 3) lie in the target's "
                  "box grown by 0.1 m (eval.failure). not_in_memory: no entry holds it; entry_absent: holding "
                  "entries exist but none is in the ranked codebook; ranked_6_20 / ranked_beyond_20: the best "
                  "holding entry ranks 6-20 / beyond 20; mislocated: it ranks in the top-5 but the predicted "
                  "location is beyond the radius."]
    pngs = meta.get("pngs", [])
    if pngs:
        lines += ["", "## Figures", ""] + [f"![{p}]({p})" for p in pngs]
    ups = meta.get("upstream", {})
    if ups:
        lines += ["", "## Upstream artifacts", ""] + [f"- {k}: `{v}`" for k, v in ups.items()]
    return "\n".join(lines) + "\n"
