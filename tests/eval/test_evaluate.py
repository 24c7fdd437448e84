"""Aggregation of `make evaluate` and selection of the tuning studies on hand-made outcomes."""

import json

import numpy as np
import pandas as pd
import pytest

from pipeline.eval.evaluate import summarise, write_outputs
from pipeline.eval.tune import breakdown_lines, markdown as tune_markdown, select
from pipeline.runner import compose


def long_table():
    """2 houses x 4 goals; lagmemo solves 4 + 2, vlmaps 2 + 2 of them; chance values given."""
    rows = []
    lag = {1000: [1, 1, 1, 1], 1001: [1, 1, 0, 0]}
    vlm = {1000: [1, 1, 0, 0], 1001: [0, 1, 1, 0]}
    mods = ["object", "text", "image", "object"]
    for h in (1000, 1001):
        for g in range(4):
            for m, v in (("lagmemo", lag[h][g]), ("vlmaps", vlm[h][g]), ("chance-random", 0.25),
                         ("chance-layout", float(g == 0))):
                rows.append({"house": h, "run": "", "method": m, "goal_id": f"g{g}", "modality": mods[g],
                             "success": float(v)})
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def ecfg():
    e = compose([]).eval.evaluate
    e.n_boot = 2000
    return e


def test_summary_pooled_gap_and_mcnemar_by_hand(ecfg):
    s = summarise(long_table(), ecfg)
    assert s["methods"] == ["lagmemo", "vlmaps", "chance-random", "chance-layout"]
    assert s["n_houses"] == 2 and s["houses"] == [1000, 1001]
    pooled = {(p["method"], p["modality"]): p for p in s["pooled"]}
    assert pooled[("lagmemo", "average")]["value"] == pytest.approx(6 / 8)
    assert pooled[("vlmaps", "average")]["value"] == pytest.approx(4 / 8)
    assert pooled[("chance-random", "average")]["value"] == pytest.approx(0.25)
    assert pooled[("chance-layout", "average")]["value"] == pytest.approx(0.25)
    assert pooled[("lagmemo", "object")]["n_goals"] == 4 and pooled[("lagmemo", "object")]["n_houses"] == 2
    # lagmemo's per-house rates 1.0 and 0.5: the bootstrap interval spans exactly them
    assert (pooled[("lagmemo", "average")]["lo"], pooled[("lagmemo", "average")]["hi"]) == (0.5, 1.0)
    gap = {g["modality"]: g for g in s["gap"]}
    assert gap["average"]["value"] == pytest.approx(2 / 8) and gap["average"]["n_goals"] == 8
    # house 1000: +2 of 4, house 1001: 0 of 4 -> resampled gaps 0, 0.25, 0.5
    assert (gap["average"]["lo"], gap["average"]["hi"]) == (0.0, 0.5)
    # discordant: house 1000 goals 2, 3 (lagmemo only), house 1001 goal 0 (lagmemo only), goal 2 (vlmaps only)
    assert s["mcnemar"] == {"a_only": 3, "b_only": 1, "n_pairs": 8, "p": pytest.approx(10 / 16)}
    per_house = {(r["house"], r["method"], r["modality"]): r for r in s["per_house"]}
    assert per_house[(1001, "lagmemo", "average")]["success"] == 0.5 and per_house[(1001, "lagmemo", "average")]["n"] == 4


def test_runs_of_one_house_are_averaged_per_goal_and_mcnemar_uses_the_first(ecfg):
    a = long_table()
    b = a.assign(run="memory.seed=1")
    b.loc[(b["method"] == "vlmaps"), "success"] = 1.0          # second run: vlmaps solves everything
    s = summarise(pd.concat([a, b]), ecfg)
    pooled = {(p["method"], p["modality"]): p for p in s["pooled"]}
    assert s["runs_per_house"] == 2
    assert pooled[("vlmaps", "average")]["value"] == pytest.approx((4 / 8 + 1) / 2)
    assert pooled[("vlmaps", "average")]["n_goals"] == 8         # goals, not goal-runs
    assert (s["mcnemar"]["a_only"], s["mcnemar"]["b_only"]) == (3, 1)


def test_outputs_are_written_with_counts(ecfg, tmp_path):
    long = long_table()
    s = summarise(long, ecfg)
    houses = pd.DataFrame([{"house": 1000, "run": "", "job": "0", "scene": "house_1000", "n_rooms": 6,
                            "floor_area_m2": 170.0, "overrides": [], "lagmemo_failures": {"ranked_too_low": 1}},
                           {"house": 1001, "run": "", "job": "1", "scene": "house_1001", "n_rooms": 8,
                            "floor_area_m2": 230.0, "overrides": [],
                            "lagmemo_failures": {"not_in_memory": 1, "ranked_too_low": 2}}])
    md = write_outputs(long, houses, s, tmp_path, {"note": "hand-made"})
    for f in ("evaluation.md", "evaluation.json", "evaluation.parquet", "evaluation_houses.png"):
        assert (tmp_path / f).stat().st_size > 0
    assert "| lagmemo | " in md and "75.0 [50.0, 100.0]" in md and "| 8 | 2 |" in md
    assert "lagmemo only 3, vlmaps only 1, two-sided p = 0.625" in md and "hand-made" in md
    assert "| 1001 | 8 | 230 | 50.0 | 50.0 | 25.0 | 25.0 |" in md
    assert "(`pipeline/eval/failures.py`, first run per house): ranked_too_low 3, not_in_memory 1." in md
    j = json.loads((tmp_path / "evaluation.json").read_text())
    assert j["mcnemar"]["p"] == pytest.approx(0.625) and len(j["house_table"]) == 2
    back = pd.read_parquet(tmp_path / "evaluation.parquet")
    assert len(back) == len(long) and set(back["method"]) == set(long["method"])


def test_tuning_selection_ties_go_to_the_earlier_configuration():
    res = [{"name": "default", "overrides": [], "pooled": 0.7, "n_goals": 180, "per_house": {2: {"success": 0.7}}},
           {"name": "b", "overrides": ["x=1"], "pooled": 0.8, "n_goals": 180, "per_house": {2: {"success": 0.8}}},
           {"name": "c", "overrides": ["x=2"], "pooled": 0.8, "n_goals": 180, "per_house": {2: {"success": 0.8}}}]
    assert select(res)["name"] == "b"
    assert select(res[:1])["name"] == "default"
    study = {"method": "vlmaps", "houses": [2], "scene": "eval_house", "budget": 8, "metric": "average",
             "selection": "highest"}
    md = tune_markdown(study, res, select(res), quick=True, complete=False)
    assert "| b (best so far) | `x=1` | 80.0 | 80.0 | 180 |" in md and "Incomplete" in md and "Quick mode" in md
    study["budget"] = 3
    assert "| b (selected) |" in tune_markdown(study, res, select(res), quick=False, complete=True)


def test_tuning_breakdown_sums_failures_over_houses_for_lagmemo_only():
    r = {"name": "default", "per_house": {
        2: {"by_modality": {"object": 0.5, "text": 1.0}, "failures": {"not_in_memory": 2, "mislocated": 1}},
        3: {"by_modality": {"object": 1.0, "text": 0.0}, "failures": {"not_in_memory": 1}}}}
    lines = breakdown_lines({"method": "lagmemo", "houses": [2, 3]}, r)
    assert lines[0] == "Configuration `default` per modality (mean over houses): object 75.0, text 50.0."
    assert "not_in_memory 3, mislocated 1." in lines[1]
    assert len(breakdown_lines({"method": "vlmaps", "houses": [2, 3]}, r)) == 1


@pytest.mark.slow
def test_make_evaluate_quick_end_to_end(tmp_path):
    """The whole `make evaluate` path on one tiny test house: multirun, aggregation, report files."""
    from pipeline.eval.evaluate import main

    out = tmp_path / "out"
    rc = main(["quick=true", "eval.evaluate.n_houses=1", f"paths.artifacts={tmp_path / 'art'}", f"out={out}",
               "eval.evaluate.n_boot=200"])
    assert rc == 0
    j = json.loads((out / "evaluation.json").read_text())
    assert j["houses"] == [1000] and j["mcnemar"]["n_pairs"] == 60
    assert {p["method"] for p in j["pooled"]} == {"lagmemo", "vlmaps", "chance-random", "chance-layout"}
    assert (out / "evaluation_houses.png").stat().st_size > 0
