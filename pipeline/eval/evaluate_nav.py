"""`make evaluate-nav`: the navigation half of the evaluation over test houses.

``python -m pipeline.eval.evaluate_nav [overrides ...]`` composes the config (``eval.evaluate``, the
``nav_*`` fields of :class:`pipeline.eval.config.EvaluationConfig`) and runs two Hydra multiruns of
``score_nav`` through the launcher that ``make evaluate`` uses (:func:`pipeline.eval.evaluate.multirun_command`;
upstream stages are shared with it through the artifact cache):

* **main**: ``nav_methods`` (lagmemo, vlmaps, frontier) on the first ``nav_n_houses`` (13) houses of
  the test split (or ``nav_seeds``);
* **ablation**: ``nav_ablations`` (lagmemo_noverify and the two ceilings oracle_goal and
  oracle_candidates, which read ground truth) on the first ``nav_ablation_houses`` (13: all) of them.

``sweep_dir=DIR`` only aggregates existing multiruns (``DIR/main``, ``DIR/ablation``); ``quick=true``
prepends the smoke-run settings of ``conf/tune/quick.yaml`` and ``nav=fast``; ``out=DIR`` writes there,
``publish=true`` into ``benchmarks/results`` (:mod:`pipeline.studies`); ``note=TEXT`` goes into the report.

Aggregation (:func:`collect_nav`, :func:`summarise_nav`): one row per (house, method, subtask) from each
job's ``score_nav`` artifact (``per_subtask.parquet``). The house is the unit: SR under the three
success rules of :mod:`pipeline.nav.score` (primary: STOP within 1.0 m of the target's footprint;
strict: STOP within 0.25 m of a view point; lenient: any stop within 1.0 m of a view point) and SPL
(primary) of a method and modality are the mean over houses of the per-house means, with a 95 % percentile
bootstrap over houses (:func:`pipeline.eval.stats.bootstrap_pooled` on the house means) and the
t-interval beside it. Paired gaps ``nav_methods[0]`` - every other method (per house over the subtasks
both ran): the same intervals, the exact sign-flip permutation test over the house gaps (primary) and
McNemar's exact test over the paired subtasks (secondary: subtasks cluster by house and by episode,
so its p is optimistic). Failure types (memory indexing / verification / navigation, from
``score_nav``) are counted per method, with the share of subtasks the agent ended by STOP. Methods
that read ground truth (``reads_ground_truth`` in the navigate attrs) are marked in every table. Writes ``evaluation_nav.{md,json,parquet}``,
``evaluation_nav_failures.png`` (stacked bars) and ``evaluation_nav_houses.png`` (one line per house
from LagMemo to each baseline) into the artifact root's ``studies/`` folder (``out=DIR`` elsewhere); with
``publish=true`` into ``benchmarks/results`` and the markdown as the ``evaluation_nav`` section of
``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.errors import UserError
from pipeline.eval.evaluate import REPO, _house_seed, _pct, multirun_command
from pipeline.eval.stats import (bootstrap_pooled, discordant, house_means, mcnemar_exact, sign_flip_test,
                                 t_interval)
from pipeline.studies import OUT_USAGE, answer_help, split_opts, study_out
from pipeline.world.splits import check_split, default_seeds

CLI_OPTS = ("sweep_dir", "out", "publish", "note", "quick")
USAGE = f"""usage: python -m pipeline.eval.evaluate_nav [options] [hydra overrides ...]   (make evaluate-nav ARGS='...')

Navigation (score_nav) of every method on the test houses, ablations on a subset, paired statistics over
houses; writes evaluation_nav.{{md,json,parquet}} and two PNGs.

options:
  quick=true       smoke run: conf/tune/quick.yaml and nav=fast
  sweep_dir=DIR    only aggregate existing multiruns (DIR/main, DIR/ablation)
  note=TEXT        a note for the report
{OUT_USAGE}
settings: eval.evaluate.nav_* (conf/eval/default.yaml), nav.* (conf/nav/default.yaml); docs/evaluation.md
"""
MODALITIES = ("object", "text", "image")
GROUPS = (*MODALITIES, "average")
METRICS = ("success", "success_strict", "success_lenient", "spl")     # the three rules of pipeline/nav/score.py, SPL
METRIC_NAMES = {"success": "SR (primary: STOP within 1.0 m of the target's footprint)",
                "success_strict": "SR strict (GOAT-Bench: STOP within 0.25 m of a view point)",
                "success_lenient": "SR lenient (any stop, forced ones too, within 1.0 m of a view point)",
                "spl": "SPL (primary success)"}
SHORT_NAMES = {"success": "SR", "success_strict": "SR strict", "success_lenient": "SR lenient", "spl": "SPL"}
FAILURES = ("memory_indexing", "verification", "navigation")
LONG_COLUMNS = ["house", "part", "method", "episode", "subtask", "goal_id", "modality", "success", "success_strict",
                "success_lenient", "stopped", "spl", "failure", "steps", "path_m", "reads_ground_truth"]
PAIR_KEYS = ["house", "episode", "subtask", "goal_id", "modality"]


def nav_seeds(ecfg) -> list[int]:
    """Houses of the navigation evaluation: ``nav_seeds`` or the first ``nav_n_houses`` of ``split``."""
    seeds = [int(s) for s in ecfg.nav_seeds] or default_seeds(str(ecfg.split), int(ecfg.nav_n_houses))
    try:
        check_split(seeds, str(ecfg.split))
    except ValueError as e:
        raise UserError(f"eval.evaluate.nav_seeds: {e}; evaluation houses must come from the {ecfg.split} split") from e
    if not seeds:
        raise UserError("eval.evaluate.nav_n_houses=0 and no nav_seeds: nothing to evaluate; set nav_n_houses >= 1")
    return seeds


def plan(ecfg, known: list[str] | None = None) -> list[dict]:
    """The multiruns: [{part, methods, seeds}] (main on every house, ablation on the first few); every
    method must be one of ``known`` (the names under ``nav.methods``) when given."""
    if known is not None:
        bad = [str(m) for m in [*ecfg.nav_methods, *ecfg.nav_ablations] if str(m) not in known]
        if bad:
            raise UserError(f"eval.evaluate.nav_methods / nav_ablations name unknown navigation methods {bad}; "
                            f"choose from {', '.join(known)} (nav.methods in conf/nav/default.yaml)")
    seeds = nav_seeds(ecfg)
    parts = [{"part": "main", "methods": [str(m) for m in ecfg.nav_methods], "seeds": seeds}]
    k = int(ecfg.nav_ablation_houses)
    if k < 0:
        raise UserError(f"eval.evaluate.nav_ablation_houses={k} must be >= 0")
    if k and len(ecfg.nav_ablations):
        parts.append({"part": "ablation", "methods": [str(m) for m in ecfg.nav_ablations], "seeds": seeds[:k]})
    if not parts[0]["methods"]:
        raise UserError("eval.evaluate.nav_methods is empty; name at least one navigation method (conf/nav/default.yaml)")
    return parts


def nav_command(ecfg, part: dict, overrides: list[str], sweep_dir: Path) -> list[str]:
    """One ``score_nav`` multirun of ``part`` (its methods through ``nav.compare``)."""
    # nav.workers=1: the launcher already runs houses side by side (the workers setting changes no result)
    sweep = [*ecfg.nav_sweep, "nav.method=all", f"nav.compare=[{','.join(part['methods'])}]", "nav.workers=1"]
    return multirun_command(ecfg, overrides, sweep_dir, stage="score_nav", seeds=part["seeds"], sweep=sweep)


def collect_nav(sweep_dirs: dict[str, Path], artifacts_root: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(long per-subtask table :data:`LONG_COLUMNS`, jobs {part, house, job, scene, seconds, nav_seconds}) of
    every job in the ``sweep_dirs`` (part -> multirun dir) that reached ``score_nav``."""
    from pipeline.store import Store

    store = Store(artifacts_root)
    long, jobs = [], []
    for part, d in sweep_dirs.items():
        for f in sorted(Path(d).glob("*/result.json")):
            r = json.loads(f.read_text())
            keys, scene = r.get("keys", {}), r["scene"]
            arts = {n: store.get(scene, n, keys.get(n, "")) for n in ("score_nav", "navigate", "explore")}
            missing = [n for n, a in arts.items() if a is None]
            if missing:
                raise UserError(f"{f}: artifacts {missing} of scene {scene} are not under {artifacts_root}; "
                                "pass the paths.artifacts the multirun used")
            house = _house_seed(arts["explore"])
            gt = arts["navigate"].attrs.get("reads_ground_truth", {}) or {}
            per = arts["score_nav"].table("per_subtask").assign(house=house, part=part)
            per["reads_ground_truth"] = per["method"].map(lambda m: bool(gt.get(m, False)))
            per["failure"] = per["failure"].fillna("").astype(str)
            long.append(per[LONG_COLUMNS])
            timing = arts["navigate"].attrs.get("timing", {}) or {}
            jobs.append({"part": part, "house": house, "job": f.parent.name, "scene": scene,
                         "seconds": float(r.get("seconds", float("nan"))),
                         "nav_seconds": float(sum(float(t.get("seconds", 0.0)) for t in timing.values())),
                         "nav_steps": int(sum(int(t.get("steps", 0)) for t in timing.values()))})
    if not long:
        raise UserError(f"{', '.join(map(str, sweep_dirs.values()))}: no job wrote result.json; did the multiruns "
                        "run (and reach stage=score_nav)?")
    return pd.concat(long, ignore_index=True), pd.DataFrame(jobs)


def _group(df: pd.DataFrame, g: str) -> pd.DataFrame:
    return df if g == "average" else df[df["modality"] == g]


def _interval(house_values: np.ndarray, labels: np.ndarray, ecfg) -> dict:
    """Mean of per-house values with the house bootstrap (primary here: few houses, no normality assumed) and the t-interval."""
    b = bootstrap_pooled(house_values, labels, n_boot=int(ecfg.n_boot), ci=float(ecfg.ci), seed=int(ecfg.boot_seed))
    _, tlo, thi = t_interval(house_values, float(ecfg.ci))
    lo, hi = (b.lo, b.hi) if b.n_houses >= 2 else (float("nan"), float("nan"))   # one house: no interval
    return {"value": b.value, "lo": lo, "hi": hi, "t_lo": tlo, "t_hi": thi, "n_houses": b.n_houses}


def summarise_nav(long: pd.DataFrame, ecfg) -> dict:
    """Per-house and pooled SR / SR(0.25 m) / SPL per method and group, paired gaps of the first
    ``nav_methods`` entry against every other method (sign-flip p primary, McNemar secondary), failure counts."""
    methods = [m for m in dict.fromkeys([*ecfg.nav_methods, *ecfg.nav_ablations]) if m in set(long["method"])] + \
        [m for m in dict.fromkeys(long["method"]) if m not in set(ecfg.nav_methods) | set(ecfg.nav_ablations)]
    perm = {"exact_max": int(ecfg.perm_exact_max), "n_mc": int(ecfg.perm_n_mc), "seed": int(ecfg.perm_seed)}
    df = long.assign(**{k: long[k].astype(float) for k in METRICS})
    per_house, pooled = [], []
    for g in GROUPS:
        sub = _group(df, g)
        for m in methods:
            sm = sub[sub["method"] == m]
            if sm.empty:
                continue
            hm = sm.groupby("house")[list(METRICS)].mean()
            cnt = sm.groupby("house").size()
            for h in hm.index:
                per_house.append({"house": int(h), "method": m, "modality": g, "n": int(cnt[h]),
                                  **{k: float(hm.loc[h, k]) for k in METRICS}})
            pooled.append({"method": m, "modality": g, "n_subtasks": int(len(sm)),
                           **{k: _interval(hm[k].to_numpy(), hm.index.to_numpy(), ecfg) for k in METRICS}})
    a = str(ecfg.nav_methods[0]) if len(ecfg.nav_methods) else methods[0]
    gaps, mcnemar = [], []
    for b in [m for m in methods if m != a and a in methods]:
        wide = df[df["method"].isin([a, b])].pivot_table(index=PAIR_KEYS, columns="method", values=list(METRICS))
        wide = wide.dropna().reset_index()
        if wide.empty:
            continue
        for g in GROUPS:
            w = _group(wide, g)
            if w.empty:
                continue
            row = {"a": a, "b": b, "modality": g, "n_subtasks": int(len(w))}
            for k in METRICS:
                d = (w[(k, a)] - w[(k, b)]).to_numpy()
                labels, hg = house_means(d, w["house"].to_numpy())
                row[k] = {**_interval(hg, labels, ecfg), "perm": sign_flip_test(hg, **perm)}
            gaps.append(row)
        bb, cc = discordant(wide[("success", a)].to_numpy() > 0.5, wide[("success", b)].to_numpy() > 0.5)
        mcnemar.append({"a": a, "b": b, "a_only": bb, "b_only": cc, "n_pairs": int(len(wide)),
                        "n_houses": int(wide["house"].nunique()), "p": mcnemar_exact(bb, cc)})
    fails = []
    for m in methods:
        sm = df[df["method"] == m]
        n = len(sm)
        counts = {t: int((sm["failure"] == t).sum()) for t in FAILURES}
        fails.append({"method": m, "n_subtasks": n, "n_success": int((sm["success"] > 0.5).sum()),
                      "n_stopped": int(sm["stopped"].astype(bool).sum()), **counts,
                      **{f"{t}_pct": 100 * counts[t] / max(n, 1) for t in FAILURES},
                      "n_houses": int(sm["house"].nunique())})
    houses = {m: sorted(int(h) for h in df.loc[df["method"] == m, "house"].unique()) for m in methods}
    gt = sorted(set(df.loc[df["reads_ground_truth"].astype(bool), "method"])) if "reads_ground_truth" in df else \
        [m for m in methods if m in _default_gt_methods()]
    return {"methods": methods, "a": a, "houses": houses, "n_houses": int(df["house"].nunique()), "reads_ground_truth": gt,
            "all_houses": sorted(int(h) for h in df["house"].unique()), "per_house": per_house, "pooled": pooled,
            "gap": gaps, "mcnemar": mcnemar, "failures": fails, "ci": float(ecfg.ci), "n_boot": int(ecfg.n_boot),
            "interval": "percentile bootstrap over houses (t-interval beside it)"}


def _default_gt_methods() -> list[str]:
    """The default method names that read ground truth (a long table without the ``reads_ground_truth`` column)."""
    from pipeline.nav.config import NavConfig, ground_truth_methods

    return ground_truth_methods(NavConfig().methods)


def _cell(d: dict | None) -> str:
    return "-" if d is None else f"{_pct(d['value'])} [{_pct(d['lo'])}, {_pct(d['hi'])}]"


def markdown(summary: dict, timing: dict, note: str = "", reads_gt: tuple | None = None) -> str:
    """The report section; ``reads_gt`` (default: the summary's ``reads_ground_truth``) are marked as ceilings."""
    ci = round(100 * summary["ci"])
    reads_gt = tuple(summary.get("reads_ground_truth", _default_gt_methods()) if reads_gt is None else reads_gt)
    pooled = {(p["method"], p["modality"]): p for p in summary["pooled"]}
    from pipeline.world.splits import split_of

    split = sorted({split_of(int(h)) for h in summary["all_houses"]})
    lines = [f"## Navigation evaluation over {' + '.join(split)} houses (`make evaluate-nav`)", "",
             f"Houses: {', '.join(f'{m} {len(h)}' for m, h in summary['houses'].items())} "
             f"(seeds {', '.join(map(str, summary['all_houses']))}). Three success rules (pipeline/nav/score.py, "
             "docs/navigation.md): primary = the agent issues STOP within the step budget, within 1.0 m geodesic of "
             "the target instance's footprint (LagMemo's rule); strict = STOP within 0.25 m geodesic of the nearest "
             "view point (GOAT-Bench); lenient = the final position, forced stops at the step limit included, within "
             "1.0 m geodesic of a view point (the earlier rule, up to about 2 m from the object). SPL = S x d0 / "
             "max(d0, path) with the primary S. Methods marked (reads ground truth) are ceilings, not methods. "
             "Percent: the mean over houses of "
             f"each house's mean over its subtasks, with a {ci} % percentile bootstrap over houses (the house is "
             "the unit; docs/evaluation.md).", ""]
    if note:
        lines += [note, ""]
    if timing:
        wall = (f"aggregated from existing multiruns (their jobs ran {timing.get('job_seconds', float('nan')):.0f} s "
                "in all)") if timing.get("aggregated_only") else \
            f"navigation part {timing['seconds']:.0f} s wall for the multiruns and aggregation" + \
            "".join(f"; {k} multirun {v:.0f} s" for k, v in (timing.get("parts") or {}).items())
        lines += [f"Run on {timing.get('machine', '-')}: {wall} ({timing['nav_seconds']:.0f} s inside `navigate` over "
                  f"{timing['nav_steps']} agent steps; the rest is upstream stages not yet cached, scoring and "
                  "pictures). Other work on the machine slows it.", ""]
    for k in METRICS:
        lines += [f"{METRIC_NAMES[k]} (%):", "", "| Method | " + " | ".join(g.capitalize() for g in GROUPS) + " | subtasks | houses |",
                  "|---|" + "---:|" * (len(GROUPS) + 2)]
        for m in summary["methods"]:
            p = pooled.get((m, "average"))
            mark = " (reads ground truth)" if m in reads_gt else ""
            lines.append(f"| {m}{mark} | " + " | ".join(_cell((pooled.get((m, g)) or {}).get(k)) for g in GROUPS)
                         + f" | {p['n_subtasks'] if p else 0} | {p[k]['n_houses'] if p else 0} |")
        lines.append("")
    if summary["gap"]:
        lines += [f"Paired gaps {summary['a']} - baseline (points; mean of the per-house gaps over the subtasks both ran, "
                  f"{ci} % house bootstrap; primary test: exact sign-flip permutation test over the house gaps, "
                  "two-sided):", "",
                  "| Baseline | Group | SR gap | houses ahead / behind / tied | permutation p | SPL gap | SPL p | "
                  "SR strict gap | SR strict p | SR lenient gap | SR lenient p | subtasks |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for g in summary["gap"]:
            t, ts = g["success"]["perm"], g["spl"]["perm"]
            mark = " (reads ground truth)" if g["b"] in reads_gt else ""
            lines.append(f"| {g['b']}{mark} | {g['modality']} | {_cell(g['success'])} | {t['n_positive']} / "
                         f"{t['n_negative']} / {t['n_zero']} | {t['p']:.3g}{'' if t['exact'] else ' (MC)'} | "
                         f"{_cell(g['spl'])} | {ts['p']:.3g} | {_cell(g['success_strict'])} | "
                         f"{g['success_strict']['perm']['p']:.3g} | {_cell(g['success_lenient'])} | "
                         f"{g['success_lenient']['perm']['p']:.3g} | {g['n_subtasks']} |")
        lines += ["", "Secondary, subtask level: McNemar exact test per baseline: "
                  + "; ".join(f"{mc['b']}: {mc['a']} only {mc['a_only']}, {mc['b']} only {mc['b_only']} of "
                              f"{mc['n_pairs']} paired subtasks, p = {mc['p']:.3g}" for mc in summary["mcnemar"])
                  + ". It treats subtasks as independent, but they cluster by house and by episode (one memory, "
                  "one map carried across the subtasks), so this p is optimistic; the permutation test is the test.", ""]
    lines += ["Failure types of the primary misses (`pipeline/nav/score.py`, first rule that applies; a forced stop "
              "at the step limit is a navigation failure unless memory indexing or verification applies; % of all "
              "subtasks, count in brackets) and the share of subtasks the agent ended by STOP:", "",
              "| Method | success | memory indexing | verification | navigation | STOP issued | subtasks | houses |",
              "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for f in summary["failures"]:
        n = max(f["n_subtasks"], 1)
        mark = " (reads ground truth)" if f["method"] in reads_gt else ""
        lines.append(f"| {f['method']}{mark} | {100 * f['n_success'] / n:.1f} ({f['n_success']}) | "
                     + " | ".join(f"{f[t + '_pct']:.1f} ({f[t]})" for t in FAILURES)
                     + f" | {100 * f['n_stopped'] / n:.1f} ({f['n_stopped']}) | {f['n_subtasks']} | {f['n_houses']} |")
    ph = pd.DataFrame(summary["per_house"])
    ph = ph[ph["modality"] == "average"]
    if len(ph):
        sr = ph.pivot_table(index="house", columns="method", values="success")
        lines += ["", "Per house (SR %, all modalities):", "", "| House | " + " | ".join(summary["methods"]) + " |",
                  "|---:|" + "---:|" * len(summary["methods"])]
        for h in sr.index:
            lines.append(f"| {h} | " + " | ".join(_pct(sr.loc[h].get(m, np.nan)) for m in summary["methods"]) + " |")
    lines += ["", "Figures next to this file: `evaluation_nav_failures.png` (outcome shares per method, stacked) and "
              "`evaluation_nav_houses.png` (SR and SPL per house, one line per house from "
              f"{summary['a']} to each baseline)."]
    return "\n".join(lines) + "\n"


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot_failures(summary: dict, path: Path, dpi: int = 110) -> None:
    """One stacked bar per method: success and the three failure types, percent of its subtasks."""
    plt = _plt()
    f = summary["failures"]
    fig, ax = plt.subplots(figsize=(3.0 + 1.1 * len(f), 3.6))
    x = np.arange(len(f))
    bottom = np.zeros(len(f))
    colours = {"success": "tab:green", "memory_indexing": "tab:orange", "verification": "tab:purple",
               "navigation": "tab:red"}
    for t in ("success", *FAILURES):
        v = np.array([100 * r["n_success"] / max(r["n_subtasks"], 1) if t == "success" else r[t + "_pct"] for r in f])
        ax.bar(x, v, bottom=bottom, color=colours[t], label=t.replace("_", " "))
        bottom += v
    gt = set(summary.get("reads_ground_truth", []))
    ax.set_xticks(x, [r["method"] + ("\n(reads GT)" if r["method"] in gt else "") for r in f], rotation=20)
    ax.set_ylabel("% of subtasks")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("Navigation outcomes by type")
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def plot_houses(summary: dict, path: Path, dpi: int = 110) -> None:
    """SR (top) and SPL (bottom) per house: one panel per baseline, a line per house from A to the baseline."""
    plt = _plt()
    a = summary["a"]
    bases = [m for m in summary["methods"] if m != a] or [a]
    ph = [r for r in summary["per_house"] if r["modality"] == "average"]
    by = {(r["house"], r["method"]): r for r in ph}
    fig, axes = plt.subplots(2, len(bases), figsize=(1.0 + 2.2 * len(bases), 6.0), squeeze=False)
    for j, b in enumerate(bases):
        for i, k in enumerate(("success", "spl")):
            ax = axes[i, j]
            for h in summary["all_houses"]:
                if (h, a) in by and (h, b) in by:
                    ya, yb = 100 * by[(h, a)][k], 100 * by[(h, b)][k]
                    ax.plot([0, 1], [ya, yb], "-o", ms=3, lw=0.8, alpha=0.7,
                            color="tab:green" if ya > yb else ("tab:red" if ya < yb else "grey"))
            ax.set_xticks([0, 1], [a, b + ("\n(reads GT)" if b in set(summary.get("reads_ground_truth", [])) else "")],
                          rotation=15)
            ax.set_xlim(-0.3, 1.3)
            ax.set_ylim(0, 100)
            ax.set_ylabel(f"{SHORT_NAMES[k]} (%)" if j == 0 else "")
    fig.suptitle("Per house (green: LagMemo ahead, red: behind)")
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def write_outputs(long: pd.DataFrame, jobs: pd.DataFrame, summary: dict, out: Path, meta: dict) -> str:
    """evaluation_nav.{parquet,json,md} and the two PNGs in ``out``; returns the markdown."""
    out.mkdir(parents=True, exist_ok=True)
    long.to_parquet(out / "evaluation_nav.parquet", index=False)
    md = markdown(summary, meta.get("timing") or {}, meta.get("note", ""))
    (out / "evaluation_nav.md").write_text(md)
    (out / "evaluation_nav.json").write_text(json.dumps(
        {**meta, **summary, "jobs": jobs.to_dict(orient="records")}, indent=1, default=str))
    plot_failures(summary, out / "evaluation_nav_failures.png")
    plot_houses(summary, out / "evaluation_nav_houses.png")
    return md


def main(argv: list[str]) -> int:
    if answer_help(argv, USAGE):
        return 0

    from pipeline import runner
    from pipeline.config import resolve_path

    opts, overrides = split_opts(argv, CLI_OPTS)
    if opts.get("quick", "false").lower() == "true":     # smoke run: tiny houses, every fast profile, nav=fast
        from omegaconf import OmegaConf

        from pipeline.eval.tune import QUICK

        overrides = list(OmegaConf.load(QUICK).overrides) + ["nav=fast"] + overrides
    try:
        cfg = runner.compose(overrides)
        ecfg = cfg.eval.evaluate
        root = resolve_path(cfg.paths.artifacts)
        dest = study_out(opts, root)
        parts = plan(ecfg, [str(m) for m in cfg.nav.methods])
        t0 = time.perf_counter()
        if "sweep_dir" in opts:
            base = resolve_path(opts["sweep_dir"])
        else:
            base = root / "_hydra" / "evaluate_nav" / datetime.now(timezone.utc).strftime("%Y-%m-%d_%H-%M-%S")
        dirs = {p["part"]: base / p["part"] for p in parts}
        if "sweep_dir" not in opts:
            job_overrides = [o for o in overrides if not o.startswith("eval.evaluate.")]
            for p in parts:
                cmd = nav_command(ecfg, p, job_overrides, dirs[p["part"]])
                print("evaluate-nav:", " ".join(cmd), flush=True)
                t1 = time.perf_counter()
                rc = subprocess.run(cmd, cwd=REPO).returncode
                p["seconds"] = round(time.perf_counter() - t1, 1)
                if rc != 0:
                    raise UserError(f"the navigation multirun '{p['part']}' failed (exit {rc}); fix it and rerun "
                                    f"(finished jobs are cached), or aggregate what finished with sweep_dir={base}")
        dirs = {k: d for k, d in dirs.items() if d.exists()}
        long, jobs = collect_nav(dirs, root)
        summary = summarise_nav(long, ecfg)
        from pipeline.eval.results import machine

        seconds = round(time.perf_counter() - t0, 1)
        timing = {"machine": machine(), "seconds": seconds, "nav_seconds": round(float(jobs["nav_seconds"].sum()), 1),
                  "nav_steps": int(jobs["nav_steps"].sum()),
                  "job_seconds": round(float(jobs["seconds"].sum()), 1),
                  "parts": {p["part"]: p["seconds"] for p in parts if "seconds" in p}, "aggregated_only": "sweep_dir" in opts}
        meta = {"sweep_dirs": {k: str(v) for k, v in dirs.items()}, "overrides": overrides, "timing": timing,
                "note": opts.get("note", ""), "parts": parts}
        md = write_outputs(long, jobs, summary, dest.path, meta)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if dest.publish:
        from pipeline.eval.results import write_results

        write_results({"evaluation_nav": md}, keep_header=True)
    print(md)
    print(f"written: {dest.path / 'evaluation_nav.md'} (.json, .parquet, the two PNGs)"
          f"{' [published]' if dest.publish else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
