"""Aggregation of `make evaluate-nav` on hand-made per-subtask tables; the seed guard; a quick end to end."""

import json

import numpy as np
import pandas as pd
import pytest

from pipeline.eval.evaluate_nav import (LONG_COLUMNS, main, nav_command, nav_seeds, plan, summarise_nav,
                                        write_outputs)
from pipeline.errors import UserError
from pipeline.runner import compose


def subtask_table():
    """2 houses x 4 subtasks (modalities object, text, image, object).

    lagmemo: house 1000 solves all 4 (SPL .5 each), house 1001 solves subtasks 0, 1 (SPL 1, .5);
    vlmaps:  house 1000 solves 0, 1 (SPL .25 each), house 1001 solves 1, 2 (SPL .5, .5);
    frontier: house 1000 only, solves nothing; oracle_goal: house 1000 only, solves all (SPL 1).
    success_strict: subtask 0 of each success; success_lenient: every success, plus frontier's subtask 1 (a
    forced stop near the goal, ``stopped`` False: every other subtask issued STOP).
    """
    mods = ["object", "text", "image", "object"]
    spec = {
        "lagmemo": {1000: ([1, 1, 1, 1], [.5, .5, .5, .5]), 1001: ([1, 1, 0, 0], [1, .5, 0, 0])},
        "vlmaps": {1000: ([1, 1, 0, 0], [.25, .25, 0, 0]), 1001: ([0, 1, 1, 0], [0, .5, .5, 0])},
        "frontier": {1000: ([0, 0, 0, 0], [0, 0, 0, 0])},
        "oracle_goal": {1000: ([1, 1, 1, 1], [1, 1, 1, 1])},
    }
    fail = {"lagmemo": "verification", "vlmaps": "memory_indexing", "frontier": "navigation", "oracle_goal": "navigation"}
    rows = []
    for m, hs in spec.items():
        for h, (s, p) in hs.items():
            for k in range(4):
                forced = m == "frontier" and k == 1
                rows.append({"house": h, "part": "ablation" if m == "oracle_goal" else "main", "method": m, "episode": 0,
                             "subtask": k, "goal_id": f"g{k}", "modality": mods[k], "success": bool(s[k]),
                             "success_strict": bool(s[k]) and k == 0, "success_lenient": bool(s[k]) or forced,
                             "stopped": not forced, "spl": float(p[k]), "failure": "" if s[k] else fail[m],
                             "steps": 200 if forced else 10, "path_m": 2.0, "reads_ground_truth": m == "oracle_goal"})
    return pd.DataFrame(rows)[LONG_COLUMNS]


@pytest.fixture(scope="module")
def ecfg():
    e = compose([]).eval.evaluate
    e.n_boot = 2000
    return e


def test_sr_spl_per_house_then_pooled(ecfg):
    s = summarise_nav(subtask_table(), ecfg)
    assert s["methods"] == ["lagmemo", "vlmaps", "frontier", "oracle_goal"] and s["a"] == "lagmemo"
    assert s["houses"] == {"lagmemo": [1000, 1001], "vlmaps": [1000, 1001], "frontier": [1000], "oracle_goal": [1000]}
    ph = {(r["house"], r["method"], r["modality"]): r for r in s["per_house"]}
    assert ph[(1001, "lagmemo", "average")]["success"] == 0.5
    assert ph[(1001, "lagmemo", "average")]["spl"] == pytest.approx(1.5 / 4)
    assert ph[(1000, "lagmemo", "object")]["n"] == 2 and ph[(1000, "lagmemo", "average")]["success_strict"] == 0.25
    pooled = {(p["method"], p["modality"]): p for p in s["pooled"]}
    lag = pooled[("lagmemo", "average")]
    assert lag["success"]["value"] == pytest.approx(0.75)                 # mean of 1.0 and 0.5
    assert lag["spl"]["value"] == pytest.approx((0.5 + 0.375) / 2)
    assert (lag["success"]["lo"], lag["success"]["hi"]) == (0.5, 1.0)      # two houses: resamples give .5, .75, 1
    assert lag["success"]["n_houses"] == 2 and lag["n_subtasks"] == 8
    fr = pooled[("frontier", "average")]["success"]                       # one house: no interval at all
    assert fr["value"] == 0.0 and np.isnan(fr["t_lo"]) and np.isnan(fr["lo"]) and np.isnan(fr["hi"])
    assert pooled[("vlmaps", "image")]["success"]["value"] == pytest.approx(0.5)   # house 1000: 0, house 1001: 1


def test_paired_gaps_sign_and_mcnemar_counts_by_hand(ecfg):
    s = summarise_nav(subtask_table(), ecfg)
    gap = {(g["b"], g["modality"]): g for g in s["gap"]}
    g = gap[("vlmaps", "average")]
    # house gaps: 1000: (4 - 2) / 4 = .5, 1001: (2 - 2) / 4 = 0 -> mean .25, lagmemo ahead
    assert g["success"]["value"] == pytest.approx(0.25) and g["success"]["value"] > 0
    assert (g["success"]["perm"]["n_positive"], g["success"]["perm"]["n_zero"]) == (1, 1)
    assert g["success"]["perm"]["p"] == 1.0 and g["success"]["perm"]["exact"]
    # SPL gaps: 1000: (2 - .5) / 4 = .375, 1001: (1.5 - 1) / 4 = .125
    assert g["spl"]["value"] == pytest.approx(0.25)
    # frontier is paired on house 1000 only; the oracle is ahead of lagmemo nowhere on success but on SPL
    assert gap[("frontier", "average")]["success"]["value"] == pytest.approx(1.0)
    assert gap[("frontier", "average")]["n_subtasks"] == 4
    assert gap[("oracle_goal", "average")]["success"]["value"] == 0.0
    assert gap[("oracle_goal", "average")]["spl"]["value"] == pytest.approx(-0.5)
    mc = {m["b"]: m for m in s["mcnemar"]}
    # discordant vs vlmaps: house 1000 subtasks 2, 3 (lagmemo only); house 1001 s0 (lagmemo only), s2 (vlmaps only)
    assert (mc["vlmaps"]["a_only"], mc["vlmaps"]["b_only"], mc["vlmaps"]["n_pairs"]) == (3, 1, 8)
    assert mc["vlmaps"]["p"] == pytest.approx(10 / 16)
    assert (mc["frontier"]["a_only"], mc["frontier"]["b_only"]) == (4, 0) and mc["frontier"]["p"] == pytest.approx(1 / 8)


def test_swapping_the_pair_flips_the_gap(ecfg):
    t = subtask_table()
    t["method"] = t["method"].map({"lagmemo": "vlmaps", "vlmaps": "lagmemo"}).fillna(t["method"])
    s = summarise_nav(t, ecfg)
    g = next(g for g in s["gap"] if g["b"] == "vlmaps" and g["modality"] == "average")
    assert g["success"]["value"] == pytest.approx(-0.25) and g["success"]["perm"]["n_negative"] == 1


def test_failure_table_counts(ecfg):
    s = summarise_nav(subtask_table(), ecfg)
    f = {r["method"]: r for r in s["failures"]}
    assert (f["lagmemo"]["n_success"], f["lagmemo"]["verification"], f["lagmemo"]["navigation"]) == (6, 2, 0)
    assert f["lagmemo"]["verification_pct"] == pytest.approx(25.0)
    assert (f["vlmaps"]["memory_indexing"], f["vlmaps"]["n_subtasks"]) == (4, 8)
    assert (f["frontier"]["navigation"], f["frontier"]["n_houses"]) == (4, 1)
    for r in s["failures"]:                               # every subtask is a success or exactly one failure type
        assert r["n_success"] + r["memory_indexing"] + r["verification"] + r["navigation"] == r["n_subtasks"]


def test_three_rules_pooled_and_paired(ecfg):
    """SR under the three rules, per house then pooled; the gaps of each rule with their sign-flip tests; the
    ceilings marked from the table's reads_ground_truth column."""
    s = summarise_nav(subtask_table(), ecfg)
    pooled = {(p["method"], p["modality"]): p for p in s["pooled"]}
    fr = pooled[("frontier", "average")]
    assert fr["success"]["value"] == 0.0 and fr["success_lenient"]["value"] == pytest.approx(0.25)
    lag = pooled[("lagmemo", "average")]
    assert lag["success_strict"]["value"] == pytest.approx((0.25 + 0.25) / 2)   # subtask 0 in both houses
    assert lag["success_lenient"]["value"] == lag["success"]["value"] == pytest.approx(0.75)
    gap = {(g["b"], g["modality"]): g for g in s["gap"]}
    g = gap[("frontier", "average")]
    assert g["success"]["value"] == pytest.approx(1.0) and g["success_lenient"]["value"] == pytest.approx(0.75)
    assert g["success_lenient"]["perm"]["n_positive"] == 1 and g["success_lenient"]["perm"]["p"] == 1.0
    assert s["reads_ground_truth"] == ["oracle_goal"]
    f = {r["method"]: r for r in s["failures"]}
    assert f["frontier"]["n_stopped"] == 3 and f["lagmemo"]["n_stopped"] == 8
    # without the column (an older table) the default ceilings of nav.methods are marked
    s2 = summarise_nav(subtask_table().drop(columns=["reads_ground_truth"]), ecfg)
    assert s2["reads_ground_truth"] == ["oracle_goal"]


def test_outputs_are_written(ecfg, tmp_path):
    t = subtask_table()
    s = summarise_nav(t, ecfg)
    jobs = pd.DataFrame([{"part": "main", "house": 1000, "job": "0", "scene": "house_1000", "seconds": 3.0,
                          "nav_seconds": 2.0, "nav_steps": 40}])
    timing = {"machine": "test box", "seconds": 5.0, "nav_seconds": 2.0, "nav_steps": 40}
    md = write_outputs(t, jobs, s, tmp_path, {"note": "hand-made", "timing": timing})
    for f in ("evaluation_nav.md", "evaluation_nav.json", "evaluation_nav.parquet"):
        assert (tmp_path / f).stat().st_size > 0
    for f in ("evaluation_nav_failures.png", "evaluation_nav_houses.png"):
        assert (tmp_path / f).read_bytes()[:4] == b"\x89PNG"
    assert "| oracle_goal (reads ground truth) |" in md and "hand-made" in md and "navigation part 5 s wall" in md
    assert "| lagmemo (reads ground truth)" not in md
    for name in ("SR (primary: STOP within 1.0 m of the target's footprint)", "SR strict (GOAT-Bench",
                 "SR lenient (any stop, forced ones too", "SPL (primary success)"):
        assert name in md
    assert "SR lenient gap | SR lenient p" in md and "STOP issued" in md
    assert "lagmemo only 3, vlmaps only 1 of 8 paired subtasks, p = 0.625" in md and "optimistic" in md
    assert "| lagmemo | 75.0 (6) | 0.0 (0) | 25.0 (2) | 0.0 (0) | 100.0 (8) | 8 | 2 |" in md
    assert "| frontier | 0.0 (0) | 0.0 (0) | 0.0 (0) | 100.0 (4) | 75.0 (3) | 4 | 1 |" in md
    assert "| 1001 | 50.0 | 50.0 | - | - |" in md
    j = json.loads((tmp_path / "evaluation_nav.json").read_text())
    assert j["mcnemar"][0]["p"] == pytest.approx(0.625) and len(j["jobs"]) == 1
    assert len(pd.read_parquet(tmp_path / "evaluation_nav.parquet")) == len(t)


def test_plan_and_command_use_the_first_test_houses():
    e = compose([]).eval.evaluate
    parts = plan(e)
    assert [p["part"] for p in parts] == ["main", "ablation"]
    # the ablation and both ceilings on all 13 houses, like the main methods
    assert parts[0]["seeds"] == list(range(1000, 1013)) and parts[1]["seeds"] == list(range(1000, 1013))
    assert parts[0]["methods"] == ["lagmemo", "vlmaps", "frontier"]
    assert parts[1]["methods"] == ["lagmemo_noverify", "oracle_goal", "oracle_candidates"]
    cmd = nav_command(e, parts[1], ["nav=fast"], "/tmp/x")
    assert "stage=score_nav" in cmd and f"scene.seed={','.join(map(str, range(1000, 1013)))}" in cmd
    assert "nav.compare=[lagmemo_noverify,oracle_goal,oracle_candidates]" in cmd and cmd[-1] == "nav=fast"
    assert plan(compose(["eval.evaluate.nav_ablation_houses=4"]).eval.evaluate)[1]["seeds"] == list(range(1000, 1004))
    assert [p["part"] for p in plan(compose(["eval.evaluate.nav_ablation_houses=0"]).eval.evaluate)] == ["main"]


def test_a_dev_seed_among_test_seeds_is_refused(capsys):
    with pytest.raises(UserError, match="test split"):
        nav_seeds(compose(["eval.evaluate.nav_seeds=[1000,5]"]).eval.evaluate)
    assert main(["eval.evaluate.nav_seeds=[1000,5]"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and "nav_seeds" in err


def test_an_unknown_navigation_method_is_refused_before_any_run(capsys):
    assert main(["eval.evaluate.nav_ablations=[oracle_goal,teleport]"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "teleport" in err and "nav.methods" in err


def test_no_gap_without_the_reference_method(ecfg):
    t = subtask_table()
    s = summarise_nav(t[t["method"] != "lagmemo"], ecfg)
    assert s["gap"] == [] and s["mcnemar"] == [] and {f["method"] for f in s["failures"]} == {"vlmaps", "frontier", "oracle_goal"}


@pytest.mark.slow
def test_make_evaluate_nav_quick_end_to_end(tmp_path):
    """The whole `make evaluate-nav` path on one tiny test house, fast profiles and nav=fast; one ablation."""
    out = tmp_path / "out"
    rc = main(["quick=true", "eval.evaluate.nav_seeds=[1000]", "eval.evaluate.nav_ablation_houses=1",
               "eval.evaluate.nav_ablations=[oracle_goal]", "nav.max_subtasks=2", f"paths.artifacts={tmp_path / 'art'}",
               f"out={out}", "eval.evaluate.n_boot=200", "runtime.progress=false"])
    assert rc == 0
    j = json.loads((out / "evaluation_nav.json").read_text())
    assert j["houses"] == {"lagmemo": [1000], "vlmaps": [1000], "frontier": [1000], "oracle_goal": [1000]}
    assert {g["b"] for g in j["gap"]} == {"vlmaps", "frontier", "oracle_goal"}
    assert all(f["n_subtasks"] == 2 for f in j["failures"])
    assert j["timing"]["nav_steps"] > 0 and j["timing"]["seconds"] > 0
    back = pd.read_parquet(out / "evaluation_nav.parquet")
    assert set(back["part"]) == {"main", "ablation"} and set(back["house"]) == {1000}
    assert (out / "evaluation_nav_failures.png").stat().st_size > 0


def test_a_method_in_both_lists_is_reported_once(ecfg):
    """A study that names a method among the main methods and the ablations gets one row per method."""
    from omegaconf import OmegaConf

    e = OmegaConf.merge(ecfg, {"nav_methods": ["lagmemo", "vlmaps", "oracle_goal"], "nav_ablations": ["oracle_goal"]})
    s = summarise_nav(subtask_table(), e)
    assert s["methods"] == ["lagmemo", "vlmaps", "oracle_goal", "frontier"]
    assert sum(1 for p in s["pooled"] if p["method"] == "oracle_goal" and p["modality"] == "average") == 1
