"""Dev-house tuning studies with equal budgets (`make tune METHOD=vlmaps|lagmemo`).

A study is a YAML file ``conf/tune/<method>.yaml`` written down before it is run: the method, the
scene config, the dev house seeds, the budget (number of configurations, the same for every
method), the metric, the selection rule and the configurations (override lists). Every
study starts from its method's paper defaults: the first configuration is named ``paper``
(``start: paper``), and exactly one configuration (no overrides) is today's default.
:func:`check_study` enforces the rules (dev seeds only, ``len(configs) == budget``, the paper
first, one default); a test checks that every study shares houses, budget, metric, start and
selection. Every configuration's result stores per-house success, per-house and pooled
per-modality success and (LagMemo) the miss causes.

``python -m pipeline.eval.tune method=vlmaps [quick=true] [only=name,...] [houses=2,...] [overrides ...]`` runs every
configuration on every study house through ``score`` (in process, sequentially; shared upstream
stages come from the cache), pools the method's success over all goals of the houses and selects
by the rule: the highest pooled success, ties to the earlier configuration. Then, per goal modality
(``per_modality_selection``, :func:`select_per_modality`): among the configurations that build the same
memory / grid as that choice (the same overrides outside ``localize.``; they differ in query settings
only), the one with the highest pooled success on that modality's goals, ties to the overall choice,
then to the earlier configuration. Since a goal's result depends only on the memory and its own
query setting, the per-modality choice's pooled success is exact without a rerun; the study prints
the ``localize.by_modality`` overrides that adopt it. ``quick=true`` adds the
cheap settings of ``conf/tune/quick.yaml`` (a smoke run, not a study result: it selects nothing); ``houses=``
runs a subset of the study's houses (likewise a smoke run that selects nothing). Writes
``tune_<method>.{json,md}`` under the artifact root's ``studies/`` folder (``out=DIR`` elsewhere); with
``publish=true`` into ``benchmarks/results`` and the markdown as the ``tune_<method>`` section of
``benchmarks/RESULTS.md`` (:mod:`pipeline.studies`).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf
from tqdm import tqdm

from pipeline.errors import UserError
from pipeline.eval.failures import sum_counts
from pipeline.studies import OUT_USAGE, answer_help, split_opts, study_out
from pipeline.world.splits import check_split

REPO = Path(__file__).resolve().parents[2]
STUDIES = REPO / "conf" / "tune"
QUICK = STUDIES / "quick.yaml"
CLI_OPTS = ("method", "quick", "only", "out", "publish", "houses")
USAGE = f"""usage: python -m pipeline.eval.tune method=vlmaps|lagmemo [options] [hydra overrides ...]   (make tune METHOD=...)

Dev-house tuning study conf/tune/<method>.yaml: every configuration through score on the study houses,
selection by pooled success; writes tune_<method>.{{json,md}}.

options:
  quick=true       smoke run (conf/tune/quick.yaml; selects nothing)
  only=a,b         run these configurations only
  houses=2,3       a subset of the study's houses (selects nothing)
{OUT_USAGE}
"""
STUDY_KEYS = ("method", "scene", "houses", "budget", "metric", "start", "selection", "per_modality_selection", "configs")
MODALITIES = ("object", "text", "image")


def load_study(method: str) -> dict:
    """The study ``conf/tune/<method>.yaml`` as a plain dict, checked by :func:`check_study`."""
    path = STUDIES / f"{method}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in STUDIES.glob("*.yaml") if p.stem != "quick")
        raise UserError(f"no tuning study {path}; choose method from {', '.join(known)}")
    study = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    check_study(study, str(path))
    return study


def check_study_rules(study: dict, keys: tuple, where: str = "study") -> None:
    """The rules every dev-house study follows (this module's and :mod:`pipeline.eval.tune_nav`'s):
    all ``keys`` present, dev houses only, ``len(configs) == budget``, exactly one configuration without
    overrides (today's default), unique string names. Raises :class:`UserError`."""
    missing = [k for k in keys if k not in study]
    if missing:
        raise UserError(f"{where}: missing keys {missing}")
    try:
        check_split(study["houses"], "dev")
    except ValueError as e:
        raise UserError(f"{where}: {e}; tuning studies use dev houses only") from e
    configs = study["configs"]
    if len(configs) != int(study["budget"]):
        raise UserError(f"{where}: {len(configs)} configurations but budget {study['budget']}")
    if sum(1 for c in configs if not list(c["overrides"])) != 1:
        raise UserError(f"{where}: exactly one configuration must be today's default (no overrides)")
    names = [c["name"] for c in configs]
    if not all(isinstance(n, str) and n for n in names):
        raise UserError(f"{where}: configuration names must be non-empty strings (YAML reads off / no / yes as "
                        f"booleans: quote them): {names}")
    if len(set(names)) != len(names):
        raise UserError(f"{where}: configuration names repeat: {names}")


def check_study(study: dict, where: str = "study") -> None:
    """Raise :class:`UserError` unless the study follows the rules (see module doc)."""
    check_study_rules(study, STUDY_KEYS, where)
    if study["configs"][0]["name"] != "paper" or study["start"] != "paper":
        raise UserError(f"{where}: the first configuration must be the method's paper defaults, named 'paper' "
                        "(start: paper), so that every study starts from the same place")


def method_rows(per_goal, method: str):
    """The per-goal rows of the study's method (``lagmemo`` matches its named variants)."""
    if method == "lagmemo":
        return per_goal[per_goal["method"].str.startswith("lagmemo")]
    return per_goal[per_goal["method"] == method]


def select(results: list[dict]) -> dict:
    """The configuration with the highest pooled success; ties go to the earlier one."""
    best = results[0]
    for r in results[1:]:
        if r["pooled"] > best["pooled"]:
            best = r
    return best


def build_overrides(overrides: list[str]) -> tuple[str, ...]:
    """The overrides that change what is built (memory, grid, ...): all but the query settings (``localize.``)."""
    return tuple(sorted(o for o in overrides if not o.lstrip("+").startswith("localize.")))


def query_overrides(overrides: list[str], method: str) -> dict[str, str]:
    """{key: value} of the ``localize.<method>.<key>=value`` overrides (the method's query settings)."""
    out = {}
    for o in overrides:
        k, _, v = o.lstrip("+").partition("=")
        if k.startswith(f"localize.{method}."):
            out[k[len(f"localize.{method}."):]] = v
    return out


def select_per_modality(study: dict, results: list[dict]) -> dict:
    """The per-modality choice (module doc): {modality: {name, success, n_goals}}, the exact ``pooled``
    success of the combination, and ``overrides`` that adopt it (the overall choice's build overrides plus
    ``++localize.by_modality.<m>.<method>.<key>=<value>`` for every query key any chosen configuration sets)."""
    method = study["method"]
    overall = select(results)
    same = [r for r in results if build_overrides(r["overrides"]) == build_overrides(overall["overrides"])]
    same = [overall] + [r for r in same if r is not overall]            # ties: the overall choice, then earlier
    out, n_s, n_g = {}, 0.0, 0
    for m in MODALITIES:
        have = [r for r in same if m in r.get("pooled_by_modality", {})]
        if not have:
            continue
        best = have[0]
        for r in have[1:]:
            if r["pooled_by_modality"][m] > best["pooled_by_modality"][m]:
                best = r
        n = int(best.get("n_by_modality", {}).get(m, 0))
        out[m] = {"name": best["name"], "success": best["pooled_by_modality"][m], "n_goals": n}
        n_s += best["pooled_by_modality"][m] * n
        n_g += n
    chosen = {m: next(r for r in results if r["name"] == c["name"]) for m, c in out.items()}
    keys = sorted({k for r in chosen.values() for k in query_overrides(r["overrides"], method)})
    defaults = _query_defaults(method, keys) if keys else {}
    adopt = list(build_overrides(overall["overrides"]))
    for m, r in chosen.items():
        q = query_overrides(r["overrides"], method)
        adopt += [f"++localize.by_modality.{m}.{method}.{k}={q.get(k, defaults[k])}" for k in keys]
    return {"by_modality": out, "pooled": n_s / n_g if n_g else float("nan"), "n_goals": n_g,
            "overall": overall["name"], "candidates": [r["name"] for r in same], "overrides": adopt}


def _query_defaults(method: str, keys: list[str]) -> dict[str, str]:
    """Today's default values of ``localize.<method>.<key>`` (as override strings)."""
    from pipeline import runner

    node = runner.compose([]).localize[method]
    return {k: str(node[k]) for k in keys}


def run_study(study: dict, extra: list[str], only: list[str] | None = None, progress: bool = True,
              on_config=None) -> list[dict]:
    """Score every configuration (or those named in ``only``) on every house; one result dict per configuration.
    ``on_config(results)`` is called after each configuration (partial results survive an interruption)."""
    from pipeline import runner

    configs = [c for c in study["configs"] if not only or c["name"] in only]
    results = []
    bar = tqdm(total=len(configs) * len(study["houses"]), desc=f"tune {study['method']}", disable=not progress)
    for c in configs:
        per_house, n_succ, n_goals = {}, 0.0, 0
        mod_s, mod_n = {}, {}               # per modality: successes and goals, pooled over the houses
        for h in study["houses"]:
            cfg = runner.compose([f"scene={study['scene']}", f"scene.seed={h}", *extra, *c["overrides"],
                                  "runtime.progress=false"])
            runner.configure_threads(cfg)
            score = runner.run_target(cfg, "score")["score"]
            pg = score.table("per_goal")
            rows = method_rows(pg, study["method"])
            by_modality = {m: float(g["success"].mean()) for m, g in rows.groupby("modality")}
            for m, g in rows.groupby("modality"):
                mod_s[m] = mod_s.get(m, 0.0) + float(g["success"].sum())
                mod_n[m] = mod_n.get(m, 0) + int(len(g))
            if study["metric"] != "average":
                rows = rows[rows["modality"] == study["metric"]]
            per_house[int(h)] = {"success": float(rows["success"].mean()) if len(rows) else float("nan"),
                                 "n": int(len(rows)), "by_modality": by_modality,
                                 "failures": {k: int(v) for k, v in score.attrs.get("failure_counts", {}).items()}}
            n_succ += float(rows["success"].sum())
            n_goals += len(rows)
            bar.update(1)
        results.append({"name": c["name"], "overrides": list(c["overrides"]), "per_house": per_house,
                        "pooled": n_succ / n_goals if n_goals else float("nan"), "n_goals": n_goals,
                        "pooled_by_modality": {m: mod_s[m] / mod_n[m] for m in sorted(mod_s)},
                        "n_by_modality": {m: mod_n[m] for m in sorted(mod_n)}})
        if on_config is not None:
            on_config(results)
    bar.close()
    return results


def machine_line() -> str:
    from pipeline.eval.results import machine

    return machine()


def markdown(study: dict, results: list[dict], chosen: dict, quick: bool, complete: bool) -> str:
    houses = list(study["houses"])
    lines = [f"## Tuning study: {study['method']} (`make tune METHOD={study['method']}`)", "",
             f"Dev houses {houses} (scene `{study['scene']}`), budget {study['budget']} configurations, "
             f"metric: {study['metric']} top-5 success, selection: {study['selection']}."
             + (" **Quick mode** (conf/tune/quick.yaml: tiny houses, fast profiles): proves the machinery only."
                if quick else "")
             + (f" **Houses subset** of the study's {study['houses_subset']}: proves the machinery only."
                if study.get("houses_subset") else "")
             + ("" if complete else f" **Incomplete**: {len(results)} of {study['budget']} configurations run."), "",
             f"Run on {machine_line()}.", "",
             "| Configuration | Overrides | " + " | ".join(f"house {h}" for h in houses)
             + " | object | text | image | pooled | goals |",
             "|---|---|" + "---:|" * (len(houses) + 5)]
    for r in results:
        mark = "" if r is not chosen else (" (selected)" if complete and not quick else " (best so far)")
        cells = [f"{100 * r['per_house'][h]['success']:.1f}" for h in houses]
        pm = r.get("pooled_by_modality", {})
        mods = [f"{100 * pm[m]:.1f}" if m in pm else "-" for m in ("object", "text", "image")]
        lines.append(f"| {r['name']}{mark} | `{' '.join(r['overrides']) or '-'}` | {' | '.join(cells)} | "
                     f"{' | '.join(mods)} | {100 * r['pooled']:.1f} | {r['n_goals']} |")
    lines += ["", *breakdown_lines(study, chosen), "", *per_modality_lines(study, results, quick, complete)]
    return "\n".join(lines) + "\n"


def per_modality_lines(study: dict, results: list[dict], quick: bool, complete: bool) -> list[str]:
    """The per-modality choice (:func:`select_per_modality`) as markdown lines."""
    pm = select_per_modality(study, results)
    if not pm["by_modality"]:
        return []
    what = "Per-modality choice" if complete and not quick else "Per-modality choice so far (not a study result)"
    out = [f"{what} (rule: {study.get('per_modality_selection', '-')}); candidates sharing the build of "
           f"`{pm['overall']}`: {', '.join(f'`{n}`' for n in pm['candidates'])}.", "",
           "| Modality | Configuration | success | goals |", "|---|---|---:|---:|"]
    for m, c in pm["by_modality"].items():
        out.append(f"| {m} | {c['name']} | {100 * c['success']:.1f} | {c['n_goals']} |")
    out += ["", f"Pooled success of the per-modality choice: {100 * pm['pooled']:.1f} over {pm['n_goals']} goals "
            f"(overall choice `{pm['overall']}`: "
            f"{100 * next(r['pooled'] for r in results if r['name'] == pm['overall']):.1f}). Adopt with: "
            f"`{' '.join(pm['overrides']) or '(no overrides: today defaults)'}`."]
    return out


def breakdown_lines(study: dict, r: dict) -> list[str]:
    """Per-modality success and (LagMemo) failure reasons of one configuration, summed over the study houses."""
    houses = [r["per_house"][h] for h in study["houses"] if h in r["per_house"]]
    mods = sorted({m for ph in houses for m in ph.get("by_modality", {})})
    if not mods:
        return []
    per_mod = ", ".join(f"{m} {100 * np.mean([ph['by_modality'].get(m, np.nan) for ph in houses]):.1f}" for m in mods)
    out = [f"Configuration `{r['name']}` per modality (mean over houses): {per_mod}."]
    fails = sum_counts(ph.get("failures", {}) for ph in houses)
    if fails and study["method"] == "lagmemo":
        out.append("Its misses on the dev houses (pipeline/eval/failures.py): "
                   + ", ".join(f"{k} {v}" for k, v in fails.items()) + ".")
    return out


def main(argv: list[str]) -> int:
    if answer_help(argv, USAGE):
        return 0

    from pipeline import runner

    opts, extra = split_opts(argv, CLI_OPTS)
    try:
        if "method" not in opts:
            raise UserError("tune: give method=vlmaps or method=lagmemo (a study in conf/tune/)")
        study = load_study(opts["method"])
        quick = opts.get("quick", "false").lower() == "true"
        if quick:
            extra = list(OmegaConf.load(QUICK).overrides) + extra
        only = [s for s in opts.get("only", "").split(",") if s]
        if opts.get("houses"):
            hs = [int(h) for h in opts["houses"].split(",") if h]
            if not hs or not set(hs) <= set(study["houses"]):
                raise UserError(f"tune: houses={opts['houses']} must be a subset of the study's houses {study['houses']}")
            study = {**study, "houses": hs, "houses_subset": list(study["houses"])}
        dest = study_out(opts, runner.compose([f"scene={study['scene']}", *extra]).paths.artifacts)
        out = dest.path
        t0 = time.perf_counter()
        results = run_study(study, extra, only,
                            on_config=lambda res: write(study, res, quick, extra, out, time.perf_counter() - t0))
        if not results:
            raise UserError(f"tune: only={opts['only']} names no configuration of the study")
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    md = write(study, results, quick, extra, out, time.perf_counter() - t0)
    if dest.publish:
        from pipeline.eval.results import write_results

        write_results({f"tune_{study['method']}": md}, keep_header=True)
    print(md)
    print(f"written: {out / ('tune_' + study['method'] + '.md')} (.json){' [published]' if dest.publish else ''}")
    return 0


def write(study: dict, results: list[dict], quick: bool, extra: list[str], out: Path, seconds: float) -> str:
    """``tune_<method>.{json,md}`` in ``out`` for the configurations run so far; returns the markdown."""
    chosen = select(results)
    complete = len(results) == int(study["budget"]) and not study.get("houses_subset")
    md = markdown(study, results, chosen, quick, complete)
    out.mkdir(parents=True, exist_ok=True)
    name = f"tune_{study['method']}"
    (out / f"{name}.md").write_text(md)
    (out / f"{name}.json").write_text(json.dumps({
        "study": study, "quick": quick, "extra_overrides": extra, "complete": complete, "results": results,
        "selected": chosen["name"] if complete and not quick else None, "best_so_far": chosen["name"],
        "per_modality": select_per_modality(study, results),
        "selected_per_modality": select_per_modality(study, results)["by_modality"] if complete and not quick else None,
        "seconds": round(seconds, 1)}, indent=1))
    return md


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
