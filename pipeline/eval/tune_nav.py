"""Dev-house navigation study of the verifier (`make tune-nav`): the settings navigation takes from dev houses.

``python -m pipeline.eval.tune_nav [study=verify] [out=DIR | publish=true] [only=name,...] [overrides ...]`` reads the
study ``conf/tune/nav/<study>.yaml`` (written down before it is run: dev houses, episodes, methods,
budget, selection rule, configurations as override lists; :func:`check_nav_study`) and runs
``make evaluate-nav`` (:mod:`pipeline.eval.evaluate_nav`) once per configuration on the study's dev
houses (``eval.evaluate.split=dev``, no ablation part, ``nav.max_episodes`` = the study's episodes;
finished jobs come from the artifact cache). Selection (:func:`select`): the configuration with the
highest mean over the study's methods of their SR (house-mean success, 1.0 m), ties to the earlier one.
Every method gets the same configurations on the same houses and episodes (one verifier serves them all).
Writes ``tune_nav_<study>.{json,md}`` under the artifact root's ``studies/`` folder (``out=DIR`` elsewhere;
every configuration's own evaluate-nav report lies under ``<out>/tune_nav_<study>/<name>/``); with
``publish=true`` into ``benchmarks/results/`` and the markdown as the ``tune_nav_<study>`` section of
``benchmarks/RESULTS.md`` (not with ``only=``; :mod:`pipeline.studies`).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from pipeline.errors import UserError
from pipeline.studies import OUT_USAGE, answer_help, split_opts, study_out

REPO = Path(__file__).resolve().parents[2]
STUDIES = REPO / "conf" / "tune" / "nav"
CLI_OPTS = ("study", "out", "publish", "only")
USAGE = f"""usage: python -m pipeline.eval.tune_nav [study=verify] [options] [hydra overrides ...]   (make tune-nav ARGS='...')

Dev-house navigation study conf/tune/nav/<study>.yaml (verify, planner, onsite): evaluate-nav once per
configuration on the study's dev houses, selection by mean SR; writes tune_nav_<study>.{{json,md}} and
every configuration's report under tune_nav_<study>/<name>/.

options:
  only=a,b         run these configurations only (never published to RESULTS.md)
{OUT_USAGE}
"""
KEYS = ("scene", "houses", "episodes", "methods", "budget", "selection", "configs")


def load_nav_study(name: str) -> dict:
    path = STUDIES / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in STUDIES.glob("*.yaml"))
        raise UserError(f"no navigation study {path}; choose study from {', '.join(known)}")
    study = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    check_nav_study(study, str(path))
    return study


def check_nav_study(study: dict, where: str = "study") -> None:
    """UserError unless: every key, dev houses only, ``len(configs) == budget``, exactly one configuration
    without overrides (today's default), unique names, episodes >= 1, at least one method."""
    from pipeline.eval.tune import check_study_rules

    check_study_rules(study, KEYS, where)
    if int(study["episodes"]) < 1 or not list(study["methods"]):
        raise UserError(f"{where}: episodes must be >= 1 and methods non-empty")


def config_result(summary: dict, methods: list[str]) -> dict:
    """{sr: {method: SR}, spl: {...}, mean_sr, n_subtasks: {...}, per_house: {method: {house: SR}}} of one
    configuration's evaluate-nav summary (``evaluation_nav.json``)."""
    avg = {r["method"]: r for r in summary["pooled"] if r["modality"] == "average"}
    missing = [m for m in methods if m not in avg]
    if missing:
        raise UserError(f"the evaluate-nav summary has no rows for {missing}")
    per_house = {}
    for r in summary["per_house"]:
        if r["modality"] == "average" and r["method"] in methods:
            per_house.setdefault(r["method"], {})[str(r["house"])] = r["success"]
    sr = {m: float(avg[m]["success"]["value"]) for m in methods}
    return {"sr": sr, "spl": {m: float(avg[m]["spl"]["value"]) for m in methods},
            "sr_by_modality": {m: {r["modality"]: float(r["success"]["value"]) for r in summary["pooled"]
                                   if r["method"] == m and r["modality"] != "average"} for m in methods},
            "n_subtasks": {m: int(avg[m]["n_subtasks"]) for m in methods},
            "mean_sr": float(np.mean([sr[m] for m in methods])), "per_house": per_house}


def select(results: list[dict]) -> str:
    """Name of the configuration with the highest ``mean_sr``; ties go to the earlier one."""
    if not results:
        raise UserError("no configuration ran")
    best = results[0]
    for r in results[1:]:
        if r["mean_sr"] > best["mean_sr"] + 1e-12:
            best = r
    return best["name"]


def markdown(res: dict) -> str:
    st = res["study"]
    methods = list(st["methods"])
    lines = [f"## Navigation study `{res['name']}` on dev houses (`make tune-nav`)", "",
             f"Scene {st['scene']}, dev houses {st['houses']}, the first {st['episodes']} episode(s) of each "
             f"({', '.join(f'{m}: {n}' for m, n in res['results'][0]['n_subtasks'].items())} subtasks), methods "
             f"{', '.join(methods)}, budget {st['budget']}. Selection: {st['selection']}. "
             f"Run on {res['machine']}; {res['seconds']} s.", "",
             "| configuration | overrides | " + " | ".join(f"{m} SR / SPL" for m in methods) + " | mean SR |",
             "|---|---|" + "---:|" * (len(methods) + 1)]
    for r in res["results"]:
        mark = " **(selected)**" if r["name"] == res["selected"] else ""
        ov = ", ".join(f"`{o}`" for o in r["overrides"]) or "(default)"
        cells = " | ".join(f"{100 * r['sr'][m]:.1f} / {100 * r['spl'][m]:.1f}" for m in methods)
        lines.append(f"| {r['name']}{mark} | {ov} | {cells} | {100 * r['mean_sr']:.1f} |")
    lines += ["", "SR by modality (object / text / image):", ""]
    for r in res["results"]:
        per = []
        for m in methods:
            by = r["sr_by_modality"][m]
            per.append(m + " " + " / ".join(f"{100 * by.get(k, float('nan')):.1f}" for k in ("object", "text", "image")))
        lines.append(f"* {r['name']}: " + "; ".join(per))
    lines += ["", f"Each configuration's full report: `{res['reports']}/<name>/evaluation_nav.md`."]
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    if answer_help(argv, USAGE):
        return 0

    from pipeline import runner
    from pipeline.eval import evaluate_nav
    from pipeline.eval.results import machine, write_results

    opts, extra = split_opts(argv, CLI_OPTS)
    name = opts.get("study", "verify")
    try:
        study = load_nav_study(name)
        configs = study["configs"]
        if "only" in opts:
            want = [s for s in opts["only"].split(",") if s]
            unknown = [w for w in want if w not in [c["name"] for c in configs]]
            if unknown:
                raise UserError(f"only={opts['only']}: unknown configurations {unknown}")
            configs = [c for c in configs if c["name"] in want]
        dest = study_out(opts, runner.compose(extra).paths.artifacts)
        out = dest.path
        reports = out / f"tune_nav_{name}"
        t0 = time.perf_counter()
        results = []
        for c in configs:
            d = reports / c["name"]
            args = ["eval.evaluate.split=dev",
                    f"eval.evaluate.nav_seeds=[{','.join(str(h) for h in study['houses'])}]",
                    f"eval.evaluate.nav_methods=[{','.join(study['methods'])}]", "eval.evaluate.nav_ablation_houses=0",
                    f"eval.evaluate.scene={study['scene']}", f"nav.max_episodes={int(study['episodes'])}",
                    f"out={d}", f"note=navigation study {name}, configuration {c['name']}", *c["overrides"], *extra]
            print(f"tune-nav: {c['name']}", flush=True)
            if evaluate_nav.main(args) != 0:
                raise UserError(f"configuration {c['name']}: evaluate-nav failed (see above)")
            summary = json.loads((d / "evaluation_nav.json").read_text())
            results.append({"name": c["name"], "overrides": list(c["overrides"]),
                            **config_result(summary, list(study["methods"]))})
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    # the defaults the configurations' overrides apply to (the selected one's values are the ones to ship)
    defaults = OmegaConf.to_container(runner.compose(extra).nav, resolve=True)
    res = {"name": name, "study": study, "results": results, "selected": select(results), "extra_overrides": extra,
           "nav_defaults": {k: defaults[k] for k in ("verify", "scan_decision", "scan_turns")},
           "reports": str(reports.relative_to(REPO)) if reports.is_relative_to(REPO) else str(reports),
           "machine": machine(), "seconds": round(time.perf_counter() - t0, 1), "partial": "only" in opts}
    md = markdown(res)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"tune_nav_{name}.json").write_text(json.dumps(res, indent=1))
    (out / f"tune_nav_{name}.md").write_text(md)
    if dest.publish and "only" not in opts:
        write_results({f"tune_nav_{name}": md}, keep_header=True)
    print(md)
    print(f"written: {out / f'tune_nav_{name}.md'} (.json; reports under {reports}){' [published]' if dest.publish else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
