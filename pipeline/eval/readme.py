"""The README's result blocks, generated from ``benchmarks/results/``: one source for every number.

The README marks each generated block with a pair of HTML comments::

    <!-- results:localisation -->
    ... generated, never edited by hand ...
    <!-- /results -->

Blocks (:data:`BLOCKS`):

* ``localisation``: the test-house localisation table of ``evaluation.json`` (`make evaluate`),
  with the interval, the house and goal counts, the rows that read ground truth labelled so, and
  two lines of reading computed from the same JSON;
* ``navigation``: the test-house navigation table of ``evaluation_nav.json`` (`make evaluate-nav`),
  with the success rules the JSON holds (an older JSON scored only the lenient rule, and says so);
* ``localisation-change``: what moved the paired gap between the earlier run (``evaluation_earlier/``),
  the same protocol with today's goals and sensor but VLMaps' earlier query (``evaluation_earlier_query/``)
  and today's run, per modality: which part came from the goals (with the sensor) and which from the query;
* ``localize-tiny``: the literal transcript ``localize_tiny.txt`` of `make localize SCENE=tiny`
  on a fresh artifact root, and its times.

A result made under an earlier configuration carries a caption line from ``readme_notes.json``
(``{"evaluation.json": {"commit": "...", "note": "..."}}``): the note is shown only while the JSON
still comes from that commit, so a rerun that replaces the JSON drops it without anyone editing text.

    python -m pipeline.eval.readme --check     # exit 1 and one line per stale block
    python -m pipeline.eval.readme --write     # rewrite the blocks in README.md
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Callable, Dict

from pipeline.studies import REPO
from pipeline.studies import RESULTS_DIR as RESULTS      # the README's tables read the tracked references
README = REPO / "README.md"
NOTES = "readme_notes.json"

BLOCK_RE = re.compile(r"(<!-- results:(?P<name>[a-z0-9_-]+) -->\n)(?P<body>.*?)(<!-- /results -->)", re.S)
MODALITIES = ("object", "text", "image", "average")

#: names a report shows; "[reads ground truth]" marks a reference that no method is given
LOC_LABELS = {"lagmemo": "LagMemo", "vlmaps": "VLMaps (dev-chosen query per modality)",
              "room-prior": "room prior [reads ground truth: the floor plan]",
              "chance-room": "room prior [reads ground truth: the floor plan]",   # the same row's older name
              "chance-random": "5 random navigable points (chance)",
              "chance-layout": "fixed 5-point layout (chance)"}
NAV_LABELS = {"lagmemo": "LagMemo", "vlmaps": "VLMaps-guided", "frontier": "frontier (no memory)",
              "lagmemo_noverify": "LagMemo, no verification",
              "oracle_goal": "oracle goal (the planner's ceiling)",
              "oracle_candidates": "oracle candidates (the verifier's ceiling)"}
#: ceilings of older navigation JSONs, which did not list the methods that read ground truth
LEGACY_NAV_GT = ("oracle",)


class ReadmeError(ValueError):
    """A missing or malformed result file or README block (one line)."""


def _pct(x: float) -> str:
    return f"{100 * x:.1f}"


def _signed(x: float) -> str:
    return f"{100 * x:+.1f}"


def _p(p: float) -> str:
    """``= 0.013`` or ``< 1e-4`` (a Monte Carlo p of 1e-5 is its resolution, not a value)."""
    return f"= {p:.2g}" if p >= 1e-4 else "< 1e-4"


def _load(results: Path, name: str) -> dict:
    f = results / name
    if not f.is_file():
        raise ReadmeError(f"{f}: missing (the README's results come from it)")
    try:
        return json.loads(f.read_text())
    except json.JSONDecodeError as e:
        raise ReadmeError(f"{f}: not JSON ({e.msg}, line {e.lineno})") from None


def _commit_and_date(machine: str) -> tuple[str, str]:
    """The ``commit abc1234, 2026-12-18 03:58 UTC`` part of a :func:`pipeline.eval.results.machine` line."""
    m = re.search(r"commit (\w+), (\d{4}-\d{2}-\d{2})", machine or "")
    return (m.group(1), m.group(2)) if m else ("unknown", "unknown")


def _note(results: Path, name: str, commit: str) -> str:
    """The caption note for result file ``name`` while it still comes from the commit the note names."""
    f = results / NOTES
    notes = json.loads(f.read_text()) if f.is_file() else {}
    entry = notes.get(name) or {}
    return str(entry.get("note", "")) if entry.get("commit") == commit else ""


def _houses(seeds: list) -> str:
    from pipeline.world.splits import split_of

    seeds = sorted(int(s) for s in seeds)
    split = " + ".join(sorted({split_of(s) for s in seeds}))
    return f"{len(seeds)} {split} houses (seeds {seeds[0]}-{seeds[-1]})"


def localisation(results: Path = RESULTS) -> str:
    """The localisation block from ``evaluation.json``."""
    d = _load(results, "evaluation.json")
    pooled = {(p["method"], p["modality"]): p for p in d["pooled"]}
    gap = {g["modality"]: g for g in d["gap"]}
    a, b = d.get("pair", ["lagmemo", "vlmaps"])
    commit, date = _commit_and_date(d.get("machine", ""))
    ci = round(100 * d.get("ci", 0.95))
    n_goals = pooled[(a, "average")]["n_goals"]
    lines = [f"Top-5 success (%) within {d['radius_m']} m, {_houses(d['houses'])} x {d['runs_per_house']} "
             f"codebook seeds, {n_goals} goals: the mean over houses with a {ci} % interval ({d['interval']}). "
             f"`make evaluate` at commit {commit}, {date}; full report "
             "[benchmarks/results/evaluation.md](benchmarks/results/evaluation.md).", ""]
    note = _note(results, "evaluation.json", commit)
    if note:
        lines += [f"*{note}*", ""]
    lines += ["| method | object | text | image | average | houses |", "|---|---:|---:|---:|---:|---:|"]
    order = [m for m in (a, b) if m in d["methods"]] + [m for m in d["methods"] if m not in (a, b)]
    for m in order:
        cells = []
        for mod in MODALITIES:
            p = pooled.get((m, mod))
            if p is None:
                cells.append("-")
            elif m in (a, b):
                cells.append(f"{_pct(p['value'])} [{_pct(p['lo'])}, {_pct(p['hi'])}]")
            else:
                cells.append(_pct(p["value"]))
        if m in (a, b):
            cells[-1] = f"**{cells[-1]}**"
        lines.append(f"| {LOC_LABELS.get(m, m)} | {' | '.join(cells)} | {pooled[(m, 'average')]['n_houses']} |")
    cells = [f"{_signed(gap[mod]['value'])} [{_signed(gap[mod]['lo'])}, {_signed(gap[mod]['hi'])}]"
             for mod in MODALITIES]
    lines.append(f"| {LOC_LABELS.get(a, a)} - {LOC_LABELS.get(b, b).split(' (')[0]} (paired, points) | "
                 f"{' | '.join(cells)} | {gap['average']['n_houses']} |")
    g = gap["average"]["perm"]
    by_mod = ", ".join(f"{mod} {_signed(gap[mod]['value'])} (p {_p(gap[mod]['perm']['p'])})"
                       for mod in MODALITIES[:3])
    ref = [m for m in d["methods"] if m not in (a, b) and "reads ground truth" in LOC_LABELS.get(m, "")]
    rnd = pooled.get(("chance-random", "average"))
    lines += ["", f"- {LOC_LABELS.get(a, a)} - {LOC_LABELS.get(b, b).split(' (')[0]}: "
                  f"{_signed(gap['average']['value'])} points on average, {LOC_LABELS.get(a, a)} ahead on "
                  f"{g['n_positive']} of {g['n_houses']} houses (sign-flip permutation test over house gaps, "
                  f"p {_p(g['p'])}); by modality {by_mod}."]
    second = []
    for m in ref:
        second.append(f"the {LOC_LABELS[m].split(' [')[0]} reads ground truth no method is given and is a "
                      f"reference, not a competitor (text goals: {_pct(pooled[(m, 'text')]['value'])} % against "
                      f"{_pct(pooled[(a, 'text')]['value'])} % for {LOC_LABELS.get(a, a)})")
    if rnd is not None:
        second.append(f"5 random navigable points find {_pct(rnd['value'])} % on average")
    if second:
        text = "; ".join(second)
        lines.append(f"- {text[0].upper()}{text[1:]}.")
    return "\n".join(lines) + "\n"


#: the runs of the ``localisation-change`` block: (results subfolder or "" for today's, what it ran with)
CHANGE_RUNS = (("evaluation_earlier", "earlier goals (every text goal named its room) and sensor (`tinyvlm_w24`), "
                                      "VLMaps' label-set query"),
               ("evaluation_earlier_query", "today's goals and sensor, VLMaps' earlier label-set query"),
               ("", "today's goals and sensor, VLMaps' dev-chosen query per modality"))


def localisation_change(results: Path = RESULTS) -> str:
    """The ``localisation-change`` block: the paired gap of the three runs of :data:`CHANGE_RUNS`."""
    runs = []
    for sub, what in CHANGE_RUNS:
        d = _load(results / sub if sub else results, "evaluation.json")
        a, b = d.get("pair", ["lagmemo", "vlmaps"])
        gap = {g["modality"]: g for g in d["gap"]}
        pooled = {(p["method"], p["modality"]): p for p in d["pooled"]}
        runs.append((what, _commit_and_date(d.get("machine", ""))[0], gap, pooled, a, b, d))
    a, b = runs[-1][4], runs[-1][5]
    la, lb = LOC_LABELS.get(a, a), LOC_LABELS.get(b, b).split(" (")[0]
    lines = [f"{la} - {lb} (paired, points; the mean over houses) in three runs of `make evaluate` on the same "
             f"{_houses(runs[-1][6]['houses'])}:", "",
             f"| run | commit | object | text | image | average | {la} / {lb} average |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for what, commit, gap, pooled, ra, rb, _ in runs:
        cells = [_signed(gap[m]["value"]) if m in gap else "-" for m in MODALITIES]
        lines.append(f"| {what} | {commit} | {' | '.join(cells)} | "
                     f"{_pct(pooled[(ra, 'average')]['value'])} / {_pct(pooled[(rb, 'average')]['value'])} |")
    (_, _, g0, *_), (_, _, g1, *_), (_, _, g2, *_) = runs
    part = ", ".join(f"{m} {_signed(g1[m]['value'] - g0[m]['value'])} / {_signed(g2[m]['value'] - g1[m]['value'])}"
                     for m in MODALITIES[:3])
    lines += ["", f"- Of the change in the average gap ({_signed(g0['average']['value'])} to "
                  f"{_signed(g2['average']['value'])}), today's goals and sensor account for "
                  f"{_signed(g1['average']['value'] - g0['average']['value'])} points and VLMaps' per-modality "
                  f"query for {_signed(g2['average']['value'] - g1['average']['value'])} (goals and sensor / query, "
                  f"by modality: {part}).",
              "- The goals and the sensor changed together between the first two runs, so these runs do not "
              "split their shares."]
    p1, p2 = runs[1][3], runs[2][3]
    v1, v2 = p1[(runs[1][5], "average")]["value"], p2[(b, "average")]["value"]
    if v2 < v1:
        lines.append(f"- {lb} finds less on the test houses with its dev-chosen per-modality query than with its "
                     f"earlier one ({_pct(v2)} against {_pct(v1)} % on average): the dev choice did not carry over. "
                     "Test houses choose nothing, so the default stays; the smaller gap, "
                     f"{_signed(min(g1['average']['value'], g2['average']['value']))} points, is the conservative figure.")
    return "\n".join(lines) + "\n"


def navigation(results: Path = RESULTS) -> str:
    """The navigation block from ``evaluation_nav.json``."""
    d = _load(results, "evaluation_nav.json")
    pooled = {(p["method"], p["modality"]): p for p in d["pooled"]}
    gaps = {(g["b"], g["modality"]): g for g in d["gap"]}
    a = d.get("a", "lagmemo")
    timing = d.get("timing", {})
    commit, date = _commit_and_date(timing.get("machine", ""))
    ci = round(100 * d.get("ci", 0.95))
    gt = set(d.get("reads_ground_truth") or [m for m in d["methods"] if m in LEGACY_NAV_GT])
    has_primary = any("success_lenient" in p for p in d["pooled"])
    if has_primary:
        metrics = [("success", "SR"), ("success_strict", "SR (0.25 m)"), ("success_lenient", "SR (lenient)"),
                   ("spl", "SPL")]
        rule = ("SR: STOP within 1.0 m geodesic of the target's footprint (primary); SR (0.25 m): STOP within "
                "0.25 m of a view point (GOAT-Bench); lenient: any stop within 1.0 m of a view point")
    else:
        metrics = [("success", "SR (lenient)"), ("success_strict", "SR (0.25 m)"), ("spl", "SPL")]
        rule = ("this run scored only the lenient rule (the agent's stop within 1.0 m geodesic of a view point) "
                "and GOAT-Bench's 0.25 m")
    lines = [f"Success and SPL (%) over {_houses(d['all_houses'])}, three episodes of 20 subtasks per house: the "
             f"mean over houses with a {ci} % house bootstrap. {rule[0].upper() + rule[1:]}. "
             f"`make evaluate-nav` at commit {commit}, {date}; full report "
             "[benchmarks/results/evaluation_nav.md](benchmarks/results/evaluation_nav.md).", ""]
    note = _note(results, "evaluation_nav.json", commit)
    if note:
        lines += [f"*{note}*", ""]
    lines += ["| method | " + " | ".join(n for _, n in metrics) + " | subtasks | houses |",
              "|---|" + "---:|" * (len(metrics) + 2)]
    for m in d["methods"]:
        p = pooled.get((m, "average"))
        if p is None:
            continue
        label = NAV_LABELS.get(m, m) + (" [reads ground truth: a ceiling]" if m in gt else "")
        cells = [f"{_pct(p[k]['value'])} [{_pct(p[k]['lo'])}, {_pct(p[k]['hi'])}]" for k, _ in metrics]
        lines.append(f"| {label} | {' | '.join(cells)} | {p['n_subtasks']} | {p['success']['n_houses']} |")
    lines.append("")
    read, fewer = [], []
    for b in [m for m in d["methods"] if m != a and (m, "average") in gaps]:
        if b in gt:                                                   # ceilings: no pairing line
            continue
        if len(d["houses"].get(b, [])) < d["n_houses"]:              # ablations on fewer houses
            fewer.append(NAV_LABELS.get(b, b))
            continue
        g = gaps[(b, "average")]["success"]
        read.append(f"{NAV_LABELS.get(a, a)} - {NAV_LABELS.get(b, b)}: {_signed(g['value'])} "
                    f"[{_signed(g['lo'])}, {_signed(g['hi'])}] SR points over {g['n_houses']} houses "
                    f"(ahead / behind / tied {g['perm']['n_positive']} / {g['perm']['n_negative']} / "
                    f"{g['perm']['n_zero']}, p {_p(g['perm']['p'])})")
    lines.append("- Paired gaps: " + "; ".join(read) + ".")
    ceilings = [m for m in d["methods"] if m in gt and (m, "average") in pooled]
    if ceilings and (a, "average") in pooled:
        lines.append("- Ceilings (they read ground truth): " + "; ".join(
            f"{NAV_LABELS.get(m, m)} {_pct(pooled[(m, 'average')]['success']['value'])} %" for m in ceilings)
            + f", against {NAV_LABELS.get(a, a)}'s {_pct(pooled[(a, 'average')]['success']['value'])} % SR.")
    fails = {f["method"]: f for f in d.get("failures", [])}
    if a in fails:
        f = fails[a]
        lines.append(f"- Where {NAV_LABELS.get(a, a)}'s subtasks fail: memory indexing "
                     f"{f['memory_indexing_pct']:.1f} %, verification {f['verification_pct']:.1f} %, "
                     f"navigation {f['navigation_pct']:.1f} % (success {100 * f['n_success'] / f['n_subtasks']:.1f} "
                     f"%)" + (f"; the rows on fewer houses ({'; '.join(fewer)}) ran on the first houses only."
                              if fewer else "."))
    return "\n".join(lines) + "\n"


def localize_tiny(results: Path = RESULTS) -> str:
    """The literal `make localize SCENE=tiny` transcript and its times."""
    f = results / "localize_tiny.txt"
    if not f.is_file():
        raise ReadmeError(f"{f}: missing (the README's first-run transcript)")
    text = f.read_text().rstrip("\n")
    total = re.search(r"score for scene tiny: ([\d.]+)s", text)
    times = re.findall(r"\[(\w+)\] (?:done \w+ in|cached \w+ \(computed in) ([\d.]+)s", text)
    if total is None or not times:
        raise ReadmeError(f"{f}: no stage times or total line (expected the output of `make localize SCENE=tiny`)")
    slowest = sorted(times, key=lambda t: -float(t[1]))[:2]
    return ("```\n" + text + "\n```\n\n"
            f"A cold run on 2 CPU cores: {float(total.group(1)):.0f} s inside the pipeline, most of it in "
            f"{slowest[0][0]} ({float(slowest[0][1]):.0f} s) and {slowest[1][0]} ({float(slowest[1][1]):.0f} s); "
            "the same command again reuses every stage and prints the table in seconds.\n")


BLOCKS: Dict[str, Callable[[Path], str]] = {"localisation": localisation, "localisation-change": localisation_change,
                                            "navigation": navigation, "localize-tiny": localize_tiny}


def render(text: str, results: Path = RESULTS) -> str:
    """``text`` (a README) with every marked block regenerated from ``results``."""
    found = set()

    def one(m: re.Match) -> str:
        name = m.group("name")
        if name not in BLOCKS:
            raise ReadmeError(f"README block 'results:{name}' is unknown (known: {', '.join(BLOCKS)})")
        found.add(name)
        return m.group(1) + BLOCKS[name](results) + m.group(4)

    out = BLOCK_RE.sub(one, text)
    missing = set(BLOCKS) - found
    if missing:
        raise ReadmeError(f"README has no block for {', '.join(sorted(missing))} "
                          f"(mark it with <!-- results:NAME --> ... <!-- /results -->)")
    return out


def stale_blocks(text: str, results: Path = RESULTS) -> list[str]:
    """Names of the blocks whose text differs from what ``results`` generates."""
    new = {m.group("name"): m.group("body") for m in BLOCK_RE.finditer(render(text, results))}
    return [m.group("name") for m in BLOCK_RE.finditer(text) if m.group("body") != new[m.group("name")]]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.eval.readme",
                                 description="Regenerate (--write) or check (--check) the README's result blocks "
                                             "from benchmarks/results/*.json.")
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", action="store_true", help="rewrite the marked blocks of the README")
    mode.add_argument("--check", action="store_true", help="exit 1 when a block differs from the results")
    ap.add_argument("--readme", type=Path, default=README, help="README path (default: the repository's)")
    ap.add_argument("--results", type=Path, default=RESULTS, help="results folder (default: benchmarks/results)")
    args = ap.parse_args(argv)
    try:
        text = args.readme.read_text()
        if args.check:
            stale = stale_blocks(text, args.results)
            for name in stale:
                print(f"{args.readme}: block 'results:{name}' differs from {args.results}; "
                      "run `python -m pipeline.eval.readme --write`", file=sys.stderr)
            return 1 if stale else 0
        new = render(text, args.results)
        if new != text:
            args.readme.write_text(new)
            print(f"wrote {args.readme}")
        return 0
    except (ReadmeError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyError as e:
        print(f"error: a result file under {args.results} lacks the key {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
