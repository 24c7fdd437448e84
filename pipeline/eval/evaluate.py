"""`make evaluate`: every method on many test houses, two chance baselines, paired statistics.

``python -m pipeline.eval.evaluate [overrides ...]`` composes the config (``eval.evaluate``, see
:class:`pipeline.eval.config.EvaluationConfig`), runs one Hydra multirun through ``score`` over the
house seeds (``scene=eval_house``, the first ``n_houses`` seeds of the test split by default, plus the
``sweep`` overrides, e.g. perception or codebook seeds) with the configured launcher (local parallel
jobs by default; upstream stages are shared through the artifact cache), then aggregates the jobs.
``python -m pipeline.eval.evaluate sweep_dir=DIR [overrides]`` only aggregates an existing multirun;
``quick=true`` prepends the cheap smoke-run settings of ``conf/tune/quick.yaml``; ``out=DIR`` writes
there, ``publish=true`` into ``benchmarks/results`` (:mod:`pipeline.studies`); ``note=TEXT`` goes into the report.

Aggregation (:func:`collect`, :func:`summarise`): one row per (house, run, method, goal) from each
job's ``score`` artifact (``per_goal.parquet``, with the number of predictions the method returned)
plus the chance rows and the room prior (:mod:`pipeline.eval.chance`; the room prior reads the floor
plan, ground truth, and is flagged so in every output); runs of one house (extra seeds) are averaged
per goal. The house is the unit (:mod:`pipeline.eval.stats`): success per method and group
(modalities, all goals, goals with one / several instances overall and within each modality, the
open-vocabulary splits, the paraphrased text goals) is the mean of the per-house rates with a
t-interval over houses; what each method returns (mean predictions per goal, share of goals with
fewer than top-k) is reported per method and group beside it; the
paired gap A - B (``methods``) gets the same interval and the exact sign-flip permutation test over
the house gaps (primary); the cluster bootstrap stays beside them; McNemar's exact test (first run
of every house) is a goal-level secondary. Seed and house variance, and the houses the power rule
asks for at the measured sd, are reported. Writes
``evaluation.{md,json,parquet}`` and ``evaluation_houses.png`` into the artifact root's ``studies/`` folder
(``out=DIR`` elsewhere); with ``publish=true`` into ``benchmarks/results`` and the markdown as the
``evaluation`` section of ``benchmarks/RESULTS.md``.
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
from pipeline.eval.chance import BASELINE_METHODS, READS_GROUND_TRUTH, chance_per_goal, label
from pipeline.eval.failures import sum_counts
from pipeline.eval.metrics import MODALITIES
from pipeline.eval.stats import (bootstrap_pooled, discordant, house_interval, house_means, houses_for_power,
                                 mcnemar_exact, sign_flip_test, variance_components)
from pipeline.studies import OUT_USAGE, answer_help, split_opts, study_out
from pipeline.world.splits import check_split, default_seeds

REPO = Path(__file__).resolve().parents[2]
CLI_OPTS = ("sweep_dir", "out", "publish", "note", "quick")
USAGE = f"""usage: python -m pipeline.eval.evaluate [options] [hydra overrides ...]   (make evaluate ARGS='...')

Every method on the test houses through score (one Hydra multirun, cached upstream), chance baselines,
paired statistics over houses; writes evaluation.{{md,json,parquet}} and evaluation_houses.png.

options:
  quick=true       smoke run: the cheap settings of conf/tune/quick.yaml
  sweep_dir=DIR    only aggregate an existing multirun
  note=TEXT        a note for the report
{OUT_USAGE}
settings: eval.evaluate.* (conf/eval/default.yaml), e.g. eval.evaluate.n_houses=5; docs/evaluation.md
"""
LONG_COLUMNS = ["house", "run", "method", "goal_id", "modality", "n_instances", "split", "paraphrase", "n_predictions",
                "success"]
# report groups beyond the modalities: goals with one ground-truth instance (the hard ones) and with several
INSTANCE_GROUPS = ("1 instance", "2+ instances")
# and the open-vocabulary split of the goal's category (unseen = never named in the sensor's training)
SPLIT_GROUPS = ("seen", "synonym", "unseen")
# text goals written with the held-out attribute synonyms (goals.parquet paraphrase)
PARAPHRASE_GROUP = "paraphrase"
# single- / multi-instance goals within each modality ("text, 1 instance")
MODALITY_INSTANCE_GROUPS = tuple(f"{m}, {g}" for m in MODALITIES for g in INSTANCE_GROUPS)


def evaluation_seeds(ecfg) -> list[int]:
    """House seeds of the evaluation: ``seeds`` or the first ``n_houses`` of ``split``; all inside ``split``."""
    seeds = [int(s) for s in ecfg.seeds] or default_seeds(str(ecfg.split), int(ecfg.n_houses))
    try:
        check_split(seeds, str(ecfg.split))
    except ValueError as e:
        raise UserError(f"eval.evaluate: {e}; evaluation houses must come from the {ecfg.split} split") from e
    return seeds


def multirun_command(ecfg, overrides: list[str], sweep_dir: Path, stage: str = "score",
                     seeds: list[int] | None = None, sweep: list[str] | None = None) -> list[str]:
    """The ``python -m pipeline -m ...`` command line of the evaluation multirun (``stage`` over ``seeds``,
    default :func:`evaluation_seeds`, with the ``sweep`` overrides, default ``ecfg.sweep``)."""
    seeds = ",".join(str(s) for s in (evaluation_seeds(ecfg) if seeds is None else seeds))
    sweep = list(ecfg.sweep) if sweep is None else list(sweep)
    # The sweep (e.g. memory.seed=0,1) comes before scene.seed: Hydra's product takes the first swept key as
    # the outer loop, so consecutive jobs (the ones the launcher runs side by side) are different houses and
    # do not wait on each other's upstream locks; the second pass over the houses finds their upstream cached.
    return [sys.executable, "-m", "pipeline", "-m", f"stage={stage}", f"scene={ecfg.scene}", *sweep,
            f"scene.seed={seeds}", f"hydra/launcher={ecfg.launcher}", f"hydra.sweep.dir={sweep_dir}", *overrides]


def _house_seed(explore) -> int:
    if "seed" not in explore.attrs:
        raise UserError(f"{explore.path}: explore attrs have no house seed; evaluate runs on procedural scenes only")
    return int(explore.attrs["seed"])


def collect(sweep_dir: Path, artifacts_root: Path, ecfg, radius_m: float) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(long per-goal table {house, run, method, goal_id, modality, success}, houses {house, run, job, scene,
    n_rooms, floor_area_m2, overrides}) of every job in ``sweep_dir`` that reached ``score``."""
    from pipeline.store import Store

    store = Store(artifacts_root)
    long, houses = [], []
    results = sorted(Path(sweep_dir).glob("*/result.json"), key=lambda p: int(p.parent.name) if p.parent.name.isdigit() else p.parent.name)
    for f in results:
        r = json.loads(f.read_text())
        keys, scene = r.get("keys", {}), r["scene"]
        arts = {n: store.get(scene, n, keys.get(n, "")) for n in ("score", "goals", "explore")}
        missing = [n for n, a in arts.items() if a is None]
        if missing:
            raise UserError(f"{f}: artifacts {missing} of scene {scene} are not under {artifacts_root}; "
                            "pass the paths.artifacts the multirun used")
        house = _house_seed(arts["explore"])
        run = " ".join(o for o in r["overrides"] if not o.startswith("scene.seed="))
        pg = arts["score"].table("per_goal")
        if "n_predictions" not in pg:
            raise UserError(f"{f}: score artifact {arts['score'].path} has no n_predictions; rerun the score stage")
        pg = pg.assign(success=pg["success"].astype(float))[["method", "goal_id", "modality", "n_predictions", "success"]]
        m = arts["explore"].zarr("map")
        goals = arts["goals"].table("goals")
        chance = pd.DataFrame(chance_per_goal(goals, np.asarray(m["navigable"][:]),
                                              m.attrs["origin_xz"], float(m.attrs["cell_m"]), radius_m,
                                              int(ecfg.chance_points), int(ecfg.layout_iters),
                                              rooms=m.attrs.get("rooms") or None)).assign(n_predictions=int(ecfg.chance_points))
        n_inst = {g: len(list(p)) for g, p in zip(goals["goal_id"], goals["positions"])}   # one position per instance
        both = pd.concat([pg, chance], ignore_index=True).assign(house=house, run=run)
        both["n_instances"] = both["goal_id"].map(n_inst).fillna(1).astype(int)
        split = dict(zip(goals["goal_id"], goals["split"])) if "split" in goals else {}
        both["split"] = both["goal_id"].map(split).fillna("").astype(str)
        para = dict(zip(goals["goal_id"], goals["paraphrase"].astype(bool))) if "paraphrase" in goals else {}
        both["paraphrase"] = both["goal_id"].map(para).fillna(False).astype(bool)
        long.append(both[LONG_COLUMNS])
        a = arts["explore"].attrs
        houses.append({"house": house, "run": run, "job": f.parent.name, "scene": scene,
                       "n_rooms": a.get("n_rooms"), "floor_area_m2": a.get("floor_area_m2"), "overrides": r["overrides"],
                       "lagmemo_failures": dict(arts["score"].attrs.get("failure_counts", {}))})
    if not long:
        raise UserError(f"{sweep_dir}: no job wrote result.json; did the multirun run (and reach stage=score)?")
    return pd.concat(long, ignore_index=True), pd.DataFrame(houses)


def _group(df: pd.DataFrame, name: str) -> pd.DataFrame:
    """Rows of one report group: a modality, ``average`` (all goals), an :data:`INSTANCE_GROUPS` or a
    :data:`SPLIT_GROUPS` entry (the goal's open-vocabulary split), :data:`PARAPHRASE_GROUP` or a
    :data:`MODALITY_INSTANCE_GROUPS` entry ("text, 1 instance")."""
    if name == "average":
        return df
    if name in MODALITY_INSTANCE_GROUPS:
        mod, inst = name.split(", ")
        return _group(_group(df, mod), inst)
    if name == PARAPHRASE_GROUP:
        return df[df["paraphrase"].astype(bool)] if "paraphrase" in df else df.iloc[0:0]
    if name in INSTANCE_GROUPS:
        if "n_instances" not in df:
            return df.iloc[0:0]
        multi = df["n_instances"] >= 2
        return df[multi] if name == "2+ instances" else df[~multi]
    if name in SPLIT_GROUPS:
        return df[df["split"] == name] if "split" in df else df.iloc[0:0]
    return df[df["modality"] == name]


def main_groups() -> tuple[str, ...]:
    """The columns of the main table."""
    return (*MODALITIES, "average", *INSTANCE_GROUPS, *SPLIT_GROUPS, PARAPHRASE_GROUP)


def groups() -> tuple[str, ...]:
    return (*main_groups(), *MODALITY_INSTANCE_GROUPS)


def returned(long: pd.DataFrame, top_k: int = 5) -> list[dict]:
    """What each method returns, per method and group: ``mean_predictions`` per goal and ``share_fewer`` (the
    share of goals, every run counted, with fewer than ``top_k`` predictions). Empty without ``n_predictions``."""
    if "n_predictions" not in long:
        return []
    out = []
    for g in groups():
        sub = _group(long, g)
        for m, sm in sub.groupby("method", sort=False):
            n = sm["n_predictions"].to_numpy(dtype=np.float64)
            out.append({"method": m, "modality": g, "mean_predictions": float(n.mean()),
                        "share_fewer": float((n < top_k).mean()), "n_goal_runs": int(len(n))})
    return out


def summarise(long: pd.DataFrame, ecfg, top_k: int = 5) -> dict:
    """Per-house and house-level success per method and group, the paired gap with the house-level
    sign-flip test, McNemar (goal-level secondary), seed and house variance, the power sizing
    (module doc of :mod:`pipeline.eval.stats`), what each method returns (:func:`returned`) and which rows
    read ground truth."""
    pair = [str(m) for m in ecfg.methods]
    kw = {"n_boot": int(ecfg.n_boot), "ci": float(ecfg.ci), "seed": int(ecfg.boot_seed)}
    ci = float(ecfg.ci)
    keys = ["house", "method", "goal_id", "modality"] + [c for c in ("n_instances", "split", "paraphrase") if c in long]
    per_goal = long.groupby(keys, as_index=False)["success"].mean()         # runs (seeds) averaged per goal
    methods = [m for m in dict.fromkeys(per_goal["method"]) if m not in BASELINE_METHODS] + \
        [m for m in BASELINE_METHODS if m in set(per_goal["method"])]

    def row(values, hs):
        iv = house_interval(values, hs, ci).as_dict()
        b = bootstrap_pooled(values, hs, **kw)
        return {**iv, "pooled": b.value, "boot_lo": b.lo, "boot_hi": b.hi}

    per_house, pooled = [], []
    for g in groups():
        sub = _group(per_goal, g)
        for m in methods:
            sm = sub[sub["method"] == m]
            if sm.empty:
                continue
            for h, hs in sm.groupby("house"):
                per_house.append({"house": int(h), "method": m, "modality": g, "n": int(len(hs)),
                                  "success": float(hs["success"].mean())})
            pooled.append({"method": m, "modality": g, **row(sm["success"].to_numpy(), sm["house"].to_numpy()),
                           "reads_ground_truth": m in READS_GROUND_TRUTH})
    runs_per_house = int(long.groupby("house")["run"].nunique().max())
    out = {"methods": methods, "pair": pair, "n_houses": int(per_goal["house"].nunique()),
           "houses": sorted(int(h) for h in per_goal["house"].unique()), "runs_per_house": runs_per_house,
           "per_house": per_house, "pooled": pooled, "gap": [], "mcnemar": None, "ci": ci,
           "n_boot": int(ecfg.n_boot), "interval": "t over house means", "variance": {}, "power": None,
           "top_k": int(top_k), "returned": returned(long, int(top_k)),
           "reads_ground_truth": {m: READS_GROUND_TRUTH[m] for m in methods if m in READS_GROUND_TRUTH},
           "labels": {m: label(m) for m in methods}}
    avg = long[long["method"].isin([m for m in methods if m not in BASELINE_METHODS])]
    for m, sm in avg.groupby("method"):
        out["variance"][m] = variance_components(sm["success"].to_numpy(), sm["house"].to_numpy(), sm["run"].to_numpy())
    if not all(m in set(per_goal["method"]) for m in pair) or len(pair) != 2:
        return out
    idx = [k for k in keys if k != "method"]
    wide = per_goal[per_goal["method"].isin(pair)].pivot_table(index=idx, columns="method",
                                                                values="success").dropna().reset_index()
    perm = {"exact_max": int(ecfg.perm_exact_max), "n_mc": int(ecfg.perm_n_mc), "seed": int(ecfg.perm_seed)}
    for g in groups():
        w = _group(wide, g)
        if len(w):
            d = (w[pair[0]] - w[pair[1]]).to_numpy()
            _, gaps = house_means(d, w["house"].to_numpy())
            test = sign_flip_test(gaps, **perm)
            out["gap"].append({"modality": g, **row(d, w["house"].to_numpy()),
                               "sd_house": float(np.std(gaps, ddof=1)) if len(gaps) > 1 else float("nan"),
                               "perm": test})
    # a gap between the pair per run too: its seed and house spread
    wr = long[long["method"].isin(pair)].pivot_table(index=["house", "run", "goal_id"], columns="method",
                                                     values="success").dropna().reset_index()
    if len(wr):
        out["variance"]["gap"] = variance_components((wr[pair[0]] - wr[pair[1]]).to_numpy(), wr["house"].to_numpy(),
                                                     wr["run"].to_numpy())
    first = long[long["run"] == long.groupby("house")["run"].transform("first")]
    fw = first[first["method"].isin(pair)].pivot_table(index=["house", "goal_id"], columns="method",
                                                       values="success").dropna()
    b, c = discordant(fw[pair[0]].to_numpy() > 0.5, fw[pair[1]].to_numpy() > 0.5)
    out["mcnemar"] = {"a_only": b, "b_only": c, "n_pairs": int(len(fw)), "p": mcnemar_exact(b, c)}
    pw = ecfg.power
    gavg = next(g for g in out["gap"] if g["modality"] == "average")
    sd = gavg["sd_house"]
    out["power"] = {"delta": float(pw.delta), "alpha": float(pw.alpha), "power": float(pw.power),
                    "sd_assumed": float(pw.sd), "houses_assumed": houses_for_power(float(pw.sd), float(pw.delta),
                                                                                    float(pw.alpha), float(pw.power)),
                    "sd_measured": sd,
                    "houses_measured": houses_for_power(sd, float(pw.delta), float(pw.alpha), float(pw.power))
                    if np.isfinite(sd) and sd > 0 else None}
    return out


def _pct(x: float) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{100 * x:.1f}"


def _cell(d: dict | None) -> str:
    return "-" if d is None else f"{_pct(d['value'])} [{_pct(d['lo'])}, {_pct(d['hi'])}]"


def markdown(summary: dict, houses: pd.DataFrame, note: str = "") -> str:
    ci = round(100 * summary["ci"])
    pooled = {(p["method"], p["modality"]): p for p in summary["pooled"]}
    n_goals = {p["method"]: p["n_goals"] for p in summary["pooled"] if p["modality"] == "average"}
    cols = [g for g in main_groups() if any(p["modality"] == g for p in summary["pooled"])]
    names = summary.get("labels") or {}
    name = lambda m: names.get(m, label(m))  # noqa: E731
    lines = ["## Evaluation over test houses (`make evaluate`)", "",
             f"{summary['n_houses']} houses (seeds {', '.join(map(str, summary['houses']))}), "
             f"{summary['runs_per_house']} run(s) per house, averaged per goal. Top-5 success (%) within the success "
             f"radius on the ground plane: the mean over houses of each house's success, with a {ci} % t-interval "
             "over the house means (the house is the unit; docs/evaluation.md). "
             "`1 instance` / `2+ instances`: goals by their number of ground-truth instances (several instances "
             "make a goal easier); `seen` / `synonym` / `unseen`: the open-vocabulary split of the goal's category "
             "(synonym: asked by another word; unseen: never named in the sensor's training); `paraphrase`: text goals "
             "whose attributes are named by held-out synonyms. Chance rows: chance-random, 5 uniform navigable points "
             "(exact expectation); chance-layout, a fixed 5-point layout per house from its navigable map alone "
             "(k-means). Rows marked **[reads ground truth]** are not chance and are no method's competitor: the room "
             "prior (reads the floor plan) puts 5 uniform points in the true rooms of the type the query names "
             "(anywhere when it names none), reading " + "; ".join(f"{label(m)}: {v}" for m, v in
                                                                   summary.get("reads_ground_truth", {}).items())
             + ".", ""]
    if note:
        lines += [note, ""]
    if summary.get("machine"):
        what = ("for aggregating an existing multirun (`sweep_dir=`; the multirun's own time is not measured here)"
                if summary.get("aggregated_only") else "for the multirun and aggregation (the launcher sets each job's "
                "threads to cores / n_jobs; other work on the machine slows it)")
        lines += [f"Run on {summary['machine']}; {summary['seconds']:.0f} s wall {what}.", ""]
    lines += [f"| Method | {' | '.join(g.capitalize() for g in cols)} | goals | houses |",
              "|---|" + "---:|" * (len(cols) + 2)]
    for m in summary["methods"]:
        cells = [_cell(pooled.get((m, g))) for g in cols]
        lines.append(f"| {name(m)} | {' | '.join(cells)} | {n_goals.get(m, 0)} | {summary['n_houses']} |")
    sub = [g for g in MODALITY_INSTANCE_GROUPS if any(p["modality"] == g for p in summary["pooled"])]
    if sub:
        lines += ["", "Single- and multi-instance goals within each modality (top-5 success %, house-mean interval):", "",
                  f"| Method | {' | '.join(sub)} |", "|---|" + "---:|" * len(sub)]
        for m in summary["methods"]:
            lines.append(f"| {name(m)} | " + " | ".join(_cell(pooled.get((m, g))) for g in sub) + " |")
    ret = {(r["method"], r["modality"]): r for r in summary.get("returned", [])}
    if ret:
        rg = [g for g in (*MODALITIES, "average") if any(k[1] == g for k in ret)]
        k = summary.get("top_k", 5)
        lines += ["", f"What each method returns: mean predictions per goal / share of goals (every run) with fewer "
                  f"than {k} (%):", "", f"| Method | {' | '.join(g.capitalize() for g in rg)} |", "|---|" + "---:|" * len(rg)]
        for m in summary["methods"]:
            cells = [f"{ret[(m, g)]['mean_predictions']:.2f} / {100 * ret[(m, g)]['share_fewer']:.1f}"
                     if (m, g) in ret else "-" for g in rg]
            lines.append(f"| {name(m)} | {' | '.join(cells)} |")
    if summary["gap"]:
        a, b = summary["pair"]
        lines += ["", f"Paired difference {a} - {b} (points; mean of the per-house gaps, {ci} % t-interval over "
                  "houses; primary test: exact sign-flip permutation test over the house gaps, two-sided):", "",
                  "| Group | Gap | house sd | houses ahead / behind / tied | permutation p | goals | houses |",
                  "|---|---:|---:|---:|---:|---:|---:|"]
        for g in summary["gap"]:
            t = g["perm"]
            lines.append(f"| {g['modality']} | {_cell(g)} | {_pct(g['sd_house'])} | {t['n_positive']} / "
                         f"{t['n_negative']} / {t['n_zero']} | {t['p']:.3g}{'' if t['exact'] else ' (MC)'} | "
                         f"{g['n_goals']} | {g['n_houses']} |")
        mc = summary["mcnemar"]
        lines += ["", f"Secondary, goal level: McNemar exact test (first run per house, {mc['n_pairs']} paired goals): "
                  f"{a} only {mc['a_only']}, {b} only {mc['b_only']}, two-sided p = {mc['p']:.3g}. It treats the "
                  "goals as independent, but they cluster by house (one memory answers them all), so this p is "
                  "optimistic; the permutation test above is the test."]
    var = summary.get("variance") or {}
    if var:
        lines += ["", "Run-to-run (seed) against house-to-house spread of per-house success (points, sd): "
                  + "; ".join(f"{m}: seed {_pct(v['sd_seed'])}, house {_pct(v['sd_house'])} "
                              f"({v['runs_per_house']} run(s) per house)" for m, v in var.items()) + "."]
    pw = summary.get("power")
    if pw:
        lines += ["", f"Sizing: {pw['houses_assumed']} houses give {round(100 * pw['power'])} % power to detect a "
                  f"{round(100 * pw['delta'])}-point average gap at alpha {pw['alpha']} with the assumed per-house "
                  f"sd of {_pct(pw['sd_assumed'])} points (paired t over house gaps); the sd measured here is "
                  f"{_pct(pw['sd_measured'])}, which asks for {pw['houses_measured'] or '-'} houses."]
    fails = failure_totals(houses)
    if fails:
        lines += ["", "LagMemo's misses by cause (`pipeline/eval/failures.py`, first run per house): "
                  + ", ".join(f"{k} {v}" for k, v in fails.items()) + "."]
    ph = pd.DataFrame(summary["per_house"])
    ph = ph[ph["modality"] == "average"].pivot_table(index="house", columns="method", values="success")
    meta = houses.drop_duplicates("house").set_index("house")
    lines += ["", "Per house (average success %, all modalities):", "",
              "| House | rooms | area m^2 | " + " | ".join(name(m) for m in summary["methods"]) + " |",
              "|---:|---:|---:|" + "---:|" * len(summary["methods"])]
    for h in ph.index:
        r, a = meta.loc[h, "n_rooms"], meta.loc[h, "floor_area_m2"]
        lines.append(f"| {h} | {r if r is not None else '-'} | {'-' if a is None else f'{float(a):.0f}'} | "
                     + " | ".join(_pct(ph.loc[h].get(m, np.nan)) for m in summary["methods"]) + " |")
    lines += ["", "Figure: `evaluation_houses.png` next to this file (one point per house and method, a line per house "
              "joining the paired methods, the house-mean interval as a bar)."]
    return "\n".join(lines) + "\n"


def failure_totals(houses: pd.DataFrame) -> dict[str, int]:
    """LagMemo failure reasons summed over the first run of every house, most frequent first."""
    if "lagmemo_failures" not in houses:
        return {}
    return sum_counts(houses.drop_duplicates("house")["lagmemo_failures"])


def plot_houses(summary: dict, path: Path, dpi: int = 110) -> None:
    """One point per house and method (average success), the pooled value and its interval beside them."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    ph = [r for r in summary["per_house"] if r["modality"] == "average"]
    pooled = {p["method"]: p for p in summary["pooled"] if p["modality"] == "average"}
    fig, ax = plt.subplots(figsize=(1.4 + 1.3 * len(summary["methods"]), 3.6))
    idx = {m: i for i, m in enumerate(summary["methods"])}
    pair = [m for m in summary.get("pair", []) if m in idx]
    if len(pair) == 2:                                   # paired: one line per house from A to B
        by = {(r["house"], r["method"]): 100 * r["success"] for r in ph}
        for h in summary["houses"]:
            if (h, pair[0]) in by and (h, pair[1]) in by:
                ya, yb = by[(h, pair[0])], by[(h, pair[1])]
                ax.plot([idx[pair[0]] - 0.12, idx[pair[1]] - 0.12], [ya, yb], lw=0.8, alpha=0.6,
                        color="tab:green" if ya > yb else ("tab:red" if ya < yb else "grey"))
    for i, m in enumerate(summary["methods"]):
        ys = np.array([r["success"] for r in ph if r["method"] == m]) * 100
        ax.scatter(np.full(len(ys), i - 0.12), ys, s=14, alpha=0.7)
        p = pooled[m]
        ax.errorbar(i + 0.15, 100 * p["value"], yerr=[[100 * (p["value"] - p["lo"])], [100 * (p["hi"] - p["value"])]],
                    fmt="s", color="k", capsize=4)
    ax.set_xticks(range(len(summary["methods"])), [f"{m} (reads GT)" if m in READS_GROUND_TRUTH else m
                                                   for m in summary["methods"]], rotation=20)
    ax.set_ylabel("top-5 success (%)")
    ax.set_ylim(0, 100)
    ax.set_title(f"{summary['n_houses']} houses; pooled {round(100 * summary['ci'])} % interval (black)")
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def write_outputs(long: pd.DataFrame, houses: pd.DataFrame, summary: dict, out: Path, meta: dict) -> str:
    """evaluation.{parquet,json,md} and evaluation_houses.png in ``out``; returns the markdown."""
    out.mkdir(parents=True, exist_ok=True)
    long.to_parquet(out / "evaluation.parquet", index=False)
    md = markdown(summary, houses, meta.get("note", ""))
    (out / "evaluation.md").write_text(md)
    (out / "evaluation.json").write_text(json.dumps(
        {**meta, **summary, "house_table": houses.to_dict(orient="records")}, indent=1, default=str))
    plot_houses(summary, out / "evaluation_houses.png")
    return md


def main(argv: list[str]) -> int:
    if answer_help(argv, USAGE):
        return 0

    from pipeline import runner
    from pipeline.config import resolve_path

    opts, overrides = split_opts(argv, CLI_OPTS)
    if opts.get("quick", "false").lower() == "true":     # smoke run: conf/tune/quick.yaml (tiny houses, fast)
        from omegaconf import OmegaConf

        from pipeline.eval.tune import QUICK

        overrides = list(OmegaConf.load(QUICK).overrides) + overrides
    try:
        cfg = runner.compose(overrides)
        ecfg = cfg.eval.evaluate
        root = resolve_path(cfg.paths.artifacts)
        dest = study_out(opts, root)
        t0 = time.perf_counter()
        if "sweep_dir" in opts:
            sweep_dir = resolve_path(opts["sweep_dir"])
        else:
            sweep_dir = root / "_hydra" / "evaluate" / datetime.now(timezone.utc).strftime("%Y-%m-%d_%H-%M-%S")
            job_overrides = [o for o in overrides if not o.startswith("eval.evaluate.")]
            cmd = multirun_command(ecfg, job_overrides, sweep_dir)
            print("evaluate:", " ".join(cmd), flush=True)
            rc = subprocess.run(cmd, cwd=REPO).returncode
            if rc != 0:
                raise UserError(f"the evaluation multirun failed (exit {rc}); fix it and rerun (finished jobs are cached), "
                                f"or aggregate what finished with sweep_dir={sweep_dir}")
        long, houses = collect(sweep_dir, root, ecfg, float(cfg.eval.success_radius_m))
        summary = summarise(long, ecfg, int(cfg.eval.top_k))
        from pipeline.eval.results import machine

        summary.update(machine=machine(), seconds=round(time.perf_counter() - t0, 1), aggregated_only="sweep_dir" in opts)
        meta = {"sweep_dir": str(sweep_dir), "overrides": overrides, "seconds": round(time.perf_counter() - t0, 1),
                "note": opts.get("note", ""), "radius_m": float(cfg.eval.success_radius_m)}
        md = write_outputs(long, houses, summary, dest.path, meta)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if dest.publish:
        from pipeline.eval.results import write_results

        write_results({"evaluation": md}, keep_header=True)
    print(md)
    print(f"written: {dest.path / 'evaluation.md'} (.json, .parquet, evaluation_houses.png)"
          f"{' [published]' if dest.publish else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
