"""Aggregation of `make evaluate` and selection of the tuning studies on hand-made outcomes."""

import json

import numpy as np
import pandas as pd
import pytest

from pipeline.eval.evaluate import summarise, write_outputs
from pipeline.eval.tune import breakdown_lines, markdown as tune_markdown, select, select_per_modality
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
    # lagmemo's per-house rates 1.0 and 0.5: t-interval 0.75 +- t_{1,.975} x 0.25 (sd 0.3536 / sqrt 2) ...
    lg = pooled[("lagmemo", "average")]
    assert lg["hi"] - 0.75 == pytest.approx(12.7062 * 0.25, rel=1e-4) and 0.75 - lg["lo"] == pytest.approx(lg["hi"] - 0.75)
    # ... and the secondary bootstrap interval spans exactly them
    assert (lg["boot_lo"], lg["boot_hi"]) == (0.5, 1.0) and lg["pooled"] == pytest.approx(0.75)
    gap = {g["modality"]: g for g in s["gap"]}
    assert gap["average"]["value"] == pytest.approx(2 / 8) and gap["average"]["n_goals"] == 8
    # house 1000: +2 of 4, house 1001: 0 of 4 -> resampled gaps 0, 0.25, 0.5
    assert (gap["average"]["boot_lo"], gap["average"]["boot_hi"]) == (0.0, 0.5)
    # house gaps 0.5 and 0: sd 0.3536; sign flips give sums +-0.5 only -> p = 1; 1 ahead, 1 tied
    assert gap["average"]["sd_house"] == pytest.approx(np.std([0.5, 0.0], ddof=1))
    assert gap["average"]["perm"]["p"] == 1.0 and gap["average"]["perm"]["exact"]
    assert (gap["average"]["perm"]["n_positive"], gap["average"]["perm"]["n_zero"]) == (1, 1)
    assert s["power"]["houses_assumed"] == 26 and s["power"]["sd_measured"] == pytest.approx(0.35355, rel=1e-4)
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
    assert "| lagmemo | " in md and "75.0 [-242.7, 392.7]" in md and "| 8 | 2 |" in md
    assert "lagmemo only 3, vlmaps only 1, two-sided p = 0.625" in md and "hand-made" in md
    assert "| average | 25.0 [" in md and "| 1 / 0 / 1 | 1 |" in md and "optimistic" in md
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
    assert "| b (best so far) | `x=1` | 80.0 | - | - | - | 80.0 | 180 |" in md and "Incomplete" in md and "Quick mode" in md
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
    assert {p["method"] for p in j["pooled"]} == {"lagmemo", "vlmaps", "chance-random", "room-prior", "chance-layout"}
    assert j["reads_ground_truth"] == {"room-prior": "the house's true room rectangles and room types"}
    assert {m: r for m, r in ((p["method"], p["reads_ground_truth"]) for p in j["pooled"])}["room-prior"] is True
    assert {r["method"] for r in j["returned"]} >= {"lagmemo", "vlmaps"}
    assert j["runs_per_house"] == 2 and j["gap"][0]["perm"]["exact"]
    assert {"1 instance", "2+ instances"} <= {p["modality"] for p in j["pooled"]}
    back = pd.read_parquet(out / "evaluation.parquet")
    assert (back["n_instances"] >= 1).all() and (back["n_instances"] >= 2).any()
    assert (back["n_predictions"] <= 5).all() and (back.loc[back["method"] == "chance-random", "n_predictions"] == 5).all()
    assert "paraphrase" in back and back.loc[back["paraphrase"], "modality"].eq("text").all()
    md = (out / "evaluation.md").read_text()
    assert "room prior (reads the floor plan) [reads ground truth]" in md and "What each method returns" in md
    assert (out / "evaluation_houses.png").stat().st_size > 0


def test_default_house_count_comes_from_the_power_sizing():
    from pipeline.eval.stats import houses_for_power

    e = compose([]).eval.evaluate
    p = e.power
    assert e.n_houses == houses_for_power(p.sd, p.delta, p.alpha, p.power) == 26
    assert any(o.startswith("memory.seed=") and len(o.split("=")[1].split(",")) >= 2 for o in e.sweep)


def test_single_and_multi_instance_groups_and_seed_variance(ecfg):
    t = long_table()
    t["n_instances"] = np.where(t["goal_id"] == "g0", 3, 1)          # g0 has three instances
    b = t.assign(run="memory.seed=1")
    b.loc[(b["method"] == "lagmemo") & (b["house"] == 1000) & (b["goal_id"] == "g1"), "success"] = 0.0
    s = summarise(pd.concat([t, b]), ecfg)
    pooled = {(p["method"], p["modality"]): p for p in s["pooled"]}
    # g0 (multi): lagmemo 1 in both houses; single (g1-g3): house 1000 (1 + .5 + 1 + 1 minus g0) ...
    assert pooled[("lagmemo", "2+ instances")]["value"] == pytest.approx(1.0)
    assert pooled[("lagmemo", "2+ instances")]["n_goals"] == 2
    # single: house 1000 g1 .5, g2 1, g3 1 -> 2.5/3; house 1001 g1 1, g2 0, g3 0 -> 1/3; mean of houses
    assert pooled[("lagmemo", "1 instance")]["value"] == pytest.approx((2.5 / 3 + 1 / 3) / 2)
    v = s["variance"]["lagmemo"]
    # house 1000 runs: 1.0 and 0.75 (var 0.03125), house 1001: 0.5 and 0.5 -> sd_seed = sqrt(0.015625) = 0.125
    assert v["runs_per_house"] == 2 and v["sd_seed"] == pytest.approx(0.125)
    assert s["variance"]["vlmaps"]["sd_seed"] == pytest.approx(0.0)
    assert "gap" in s["variance"]


def test_open_vocabulary_split_groups(ecfg):
    t = long_table()
    t["split"] = t["goal_id"].map({"g0": "seen", "g1": "seen", "g2": "unseen", "g3": "synonym"})
    s = summarise(t, ecfg)
    pooled = {(p["method"], p["modality"]): p for p in s["pooled"]}
    # lagmemo: seen goals g0, g1 solved in both houses; unseen g2 only in house 1000; synonym g3 the same
    assert pooled[("lagmemo", "seen")]["value"] == pytest.approx(1.0)
    assert pooled[("lagmemo", "unseen")]["value"] == pytest.approx(0.5)
    assert pooled[("vlmaps", "unseen")]["value"] == pytest.approx(0.5) and pooled[("vlmaps", "synonym")]["value"] == 0
    assert pooled[("lagmemo", "seen")]["n_goals"] == 4 and pooled[("lagmemo", "seen")]["n_houses"] == 2
    gap = {g["modality"]: g for g in s["gap"]}
    assert gap["seen"]["value"] == pytest.approx(0.25) and gap["synonym"]["value"] == pytest.approx(0.5)
    assert "seen" not in {p["modality"] for p in summarise(long_table(), ecfg)["pooled"]}   # no column, no rows


def test_room_prior_flagged_as_reading_ground_truth_in_the_outputs(ecfg, tmp_path):
    long = long_table()
    prior = long[long["method"] == "chance-random"].assign(method="room-prior", success=0.75)
    long = pd.concat([long, prior], ignore_index=True)
    s = summarise(long, ecfg)
    assert s["methods"] == ["lagmemo", "vlmaps", "chance-random", "chance-layout", "room-prior"]
    assert s["reads_ground_truth"] == {"room-prior": "the house's true room rectangles and room types"}
    flags = {p["method"]: p["reads_ground_truth"] for p in s["pooled"] if p["modality"] == "average"}
    assert flags == {"lagmemo": False, "vlmaps": False, "chance-random": False, "chance-layout": False, "room-prior": True}
    assert "room-prior" not in s["variance"]                      # not a method: no seed / house spread
    houses = pd.DataFrame([{"house": h, "run": "", "job": str(i), "scene": f"house_{h}", "n_rooms": 6,
                            "floor_area_m2": 170.0, "overrides": []} for i, h in enumerate((1000, 1001))])
    md = write_outputs(long, houses, s, tmp_path, {})
    assert "| room prior (reads the floor plan) [reads ground truth] | " in md
    assert "| chance-random | " in md and "chance-room" not in md
    j = json.loads((tmp_path / "evaluation.json").read_text())
    assert j["labels"]["room-prior"] == "room prior (reads the floor plan) [reads ground truth]"


def test_predictions_returned_and_modality_instance_rows(ecfg, tmp_path):
    t = long_table()
    t["n_instances"] = np.where(t["goal_id"] == "g0", 3, 1)           # g0 (object) has three instances
    t["paraphrase"] = t["goal_id"] == "g1"                             # g1 (text) is a paraphrase
    # lagmemo always returns 5; vlmaps returns 2 on text goal g1 and 5 elsewhere; chance rows 5
    t["n_predictions"] = np.where((t["method"] == "vlmaps") & (t["goal_id"] == "g1"), 2, 5)
    s = summarise(t, ecfg)
    ret = {(r["method"], r["modality"]): r for r in s["returned"]}
    assert ret[("lagmemo", "text")]["mean_predictions"] == 5 and ret[("lagmemo", "text")]["share_fewer"] == 0
    assert ret[("vlmaps", "text")]["mean_predictions"] == 2 and ret[("vlmaps", "text")]["share_fewer"] == 1
    assert ret[("vlmaps", "average")]["mean_predictions"] == pytest.approx((2 * 2 + 6 * 5) / 8)
    assert ret[("vlmaps", "average")]["share_fewer"] == pytest.approx(2 / 8)
    pooled = {(p["method"], p["modality"]): p for p in s["pooled"]}
    # object goals: g0 multi (lagmemo solves both houses), g3 single (house 1000 only)
    assert pooled[("lagmemo", "object, 2+ instances")]["value"] == 1.0
    assert pooled[("lagmemo", "object, 1 instance")]["value"] == pytest.approx(0.5)
    assert pooled[("lagmemo", "object, 1 instance")]["n_goals"] == 2
    assert ("lagmemo", "text, 2+ instances") not in pooled            # no multi-instance text goal
    assert pooled[("vlmaps", "paraphrase")]["value"] == 1.0 and pooled[("vlmaps", "paraphrase")]["n_goals"] == 2
    gap = {g["modality"] for g in s["gap"]}
    assert {"object, 1 instance", "object, 2+ instances", "paraphrase"} <= gap
    houses = pd.DataFrame([{"house": h, "run": "", "job": str(i), "scene": f"house_{h}", "n_rooms": 6,
                            "floor_area_m2": 170.0, "overrides": []} for i, h in enumerate((1000, 1001))])
    md = write_outputs(t, houses, s, tmp_path, {})
    assert "| vlmaps | 5.00 / 0.0 | 2.00 / 100.0 | 5.00 / 0.0 | 4.25 / 25.0 |" in md
    assert "| Method | object, 1 instance | object, 2+ instances | text, 1 instance | image, 1 instance |" in md


def _res(name, overrides, by_mod, n=(20, 20, 20)):
    n_by = dict(zip(("object", "text", "image"), n))
    pooled = sum(by_mod[m] * n_by[m] for m in by_mod) / sum(n_by.values())
    return {"name": name, "overrides": overrides, "pooled": pooled, "n_goals": sum(n_by.values()),
            "per_house": {2: {"success": pooled}}, "pooled_by_modality": dict(by_mod), "n_by_modality": n_by}


def test_per_modality_choice_by_hand():
    """VLMaps: every configuration is a query setting; labels wins overall, threshold on text, contrast on image."""
    res = [_res("paper", ["localize.vlmaps.mode=labels", "localize.vlmaps.closing_iters=3"],
                {"object": 0.6, "text": 0.2, "image": 0.3}),
           _res("threshold", ["localize.vlmaps.mode=threshold"], {"object": 0.4, "text": 0.35, "image": 0.3}),
           _res("contrast", ["localize.vlmaps.mode=contrast"], {"object": 0.3, "text": 0.3, "image": 0.4}),
           _res("contrast-b", ["localize.vlmaps.mode=contrast", "localize.vlmaps.smooth_sigma_cells=2.0"],
                {"object": 0.3, "text": 0.3, "image": 0.4})]          # ties with contrast: the earlier wins
    study = {"method": "vlmaps", "houses": [2], "scene": "eval_house", "budget": 4, "metric": "average",
             "selection": "highest", "per_modality_selection": "per modality"}
    pm = select_per_modality(study, res)
    assert pm["overall"] == "paper"
    assert {m: c["name"] for m, c in pm["by_modality"].items()} == {"object": "paper", "text": "threshold",
                                                                    "image": "contrast"}
    assert pm["pooled"] == pytest.approx((0.6 + 0.35 + 0.4) / 3) and pm["n_goals"] == 60
    o = set(pm["overrides"])
    assert {"++localize.by_modality.object.vlmaps.mode=labels", "++localize.by_modality.text.vlmaps.mode=threshold",
            "++localize.by_modality.image.vlmaps.mode=contrast", "++localize.by_modality.object.vlmaps.closing_iters=3",
            "++localize.by_modality.text.vlmaps.closing_iters=3"} <= o          # closing: today's default (3)
    md = tune_markdown(study, res, select(res), quick=False, complete=True)
    assert "| text | threshold | 35.0 | 20 |" in md and "Per-modality choice (rule: per modality)" in md
    # the adopted overrides compose and give each modality its setting
    from pipeline.eval.config import modality_query

    loc = compose(pm["overrides"]).localize
    assert [modality_query(loc, "vlmaps", m).mode for m in ("object", "text", "image")] == ["labels", "threshold",
                                                                                          "contrast"]


def test_per_modality_choice_stays_on_the_selected_memory():
    """LagMemo: a per-modality winner that builds another memory is not a candidate (its memory is not the one
    adopted); among the configurations on the selected memory, nms 0 wins on object goals."""
    res = [_res("paper", ["memory.codebook.k1=32", "localize.lagmemo.nms_radius=0.0"],
                {"object": 0.9, "text": 0.3, "image": 0.1}),
           _res("default", [], {"object": 0.5, "text": 0.5, "image": 0.5}),
           _res("nms-0", ["localize.lagmemo.nms_radius=0.0"], {"object": 0.6, "text": 0.4, "image": 0.45})]
    study = {"method": "lagmemo", "houses": [2], "per_modality_selection": "rule"}
    pm = select_per_modality(study, res)
    assert pm["overall"] == "default" and pm["candidates"] == ["default", "nms-0"]
    assert {m: c["name"] for m, c in pm["by_modality"].items()} == {"object": "nms-0", "text": "default",
                                                                    "image": "default"}
    assert set(pm["overrides"]) == {"++localize.by_modality.object.lagmemo.nms_radius=0.0",
                                    "++localize.by_modality.text.lagmemo.nms_radius=1.0",
                                    "++localize.by_modality.image.lagmemo.nms_radius=1.0"}
    assert pm["pooled"] == pytest.approx((0.6 + 0.5 + 0.5) / 3)
