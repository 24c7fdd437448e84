"""The verifier's calibration study: AUC and threshold choice on hand-made scores, the image-mode rule,
the study end to end on the tiny house (its scores are the verifier's own), and refused seeds."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf

from pipeline.nav.calibrate import (best_scan_threshold, best_threshold, floor_to, instance_labels, main, rates,
                                    replay_view, roc_auc, scan_matrix, scan_rates, study, summarize)
from pipeline.nav.config import VerifyConfig

ROOT = Path(__file__).resolve().parents[2]


# -- AUC -------------------------------------------------------------------------------------------------

def test_auc_hand_cases():
    assert roc_auc([3, 4], [1, 2]) == 1.0
    assert roc_auc([1, 2], [3, 4]) == 0.0
    assert roc_auc([1], [1]) == 0.5
    assert roc_auc([1, 3], [2]) == 0.5
    # pairs (2,1) (2,2) (2,1) (2,2): wins 1 + 0.5 + 1 + 0.5 of 4
    assert roc_auc([2, 2], [1, 2]) == 0.75
    # pos 0.9 beats all three; 0.4 beats 0.1 and ties 0.4: (3 + 1.5) / 6
    assert roc_auc([0.9, 0.4], [0.1, 0.4, 0.6]) == pytest.approx(4.5 / 6)
    assert np.isnan(roc_auc([], [1.0])) and np.isnan(roc_auc([1.0], []))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(-5, 5), min_size=1, max_size=12), st.lists(st.integers(-5, 5), min_size=1, max_size=12))
def test_auc_equals_pairwise_count(pos, neg):
    p, n = np.asarray(pos, float)[:, None], np.asarray(neg, float)[None, :]
    brute = ((p > n).sum() + 0.5 * (p == n).sum()) / (p.size * n.size)
    assert roc_auc(pos, neg) == pytest.approx(brute)
    assert roc_auc(neg, pos) == pytest.approx(1.0 - brute)


# -- threshold -------------------------------------------------------------------------------------------

def test_best_threshold_hand_case():
    # t=0.1: (1, 1) .5; 0.5: (1, .5) .75; 0.6: (2/3, .5) .583; 0.7: (2/3, 0) .833; 0.9: (1/3, 0) .667
    t, bal, tpr, fpr = best_threshold([0.5, 0.7, 0.9], [0.1, 0.6])
    assert t == 0.7 and bal == pytest.approx(5 / 6) and tpr == pytest.approx(2 / 3) and fpr == 0.0


def test_best_threshold_ties_go_to_the_lower():
    # t=2: (1, .5) .75 and t=4: (.5, 0) .75 tie; t=1 and t=3 give .5
    t, bal, tpr, fpr = best_threshold([2, 4], [1, 3])
    assert (t, bal, tpr, fpr) == (2.0, 0.75, 1.0, 0.5)
    # no separation at all: every threshold gives 0.5, the lowest wins (accept everything)
    assert best_threshold([1, 1], [1])[0] == 1.0


def test_rates_and_rounding():
    assert rates([0.2, 0.3, 0.4], [0.1, 0.3], 0.3) == (pytest.approx(2 / 3), 0.5)
    assert floor_to(0.19349, 4) == 0.1934 and floor_to(0.3, 4) == 0.3 and floor_to(-0.12341, 4) == -0.1235
    df = pd.DataFrame({"positive": [True, True, False], "s": [0.123456, 0.5, 0.1]})
    r = summarize(df, "s", 4)
    assert r["threshold"] == 0.1234 and r["tpr"] == 1.0 and r["fpr"] == 0.0 and r["auc"] == 1.0


def _frames(mod, sensor, orb, positive):
    return pd.DataFrame({"modality": mod, "kind": ["target" if p else "other" for p in positive],
                         "positive": positive, "sensor": sensor, "orb_inliers": orb})


def test_image_mode_goes_to_the_higher_auc():
    cur = OmegaConf.structured(VerifyConfig)
    lab = [True, True, False, False]
    emb_wins = pd.concat([_frames("image", [0.9, 0.8, 0.1, 0.2], [3, 9, 5, 7], lab),
                          _frames("object", [0.5, 0.6, 0.2, 0.1], np.nan, lab)])
    r = study(emb_wins, cur)
    assert r["scores"]["image/embedding"]["auc"] == 1.0 and r["scores"]["image/orb"]["auc"] == 0.5
    assert r["chosen"]["image_mode"] == "embedding" and r["chosen"]["image_threshold"] == 0.8
    assert r["chosen"]["text_threshold"] == 0.5
    orb_wins = _frames("image", [0.1, 0.8, 0.9, 0.2], [30, 20, 5, 7], lab)
    r = study(orb_wins, cur)
    assert r["chosen"]["image_mode"] == "orb" and r["chosen"]["orb_min_inliers"] == 20
    tie = _frames("image", [0.9, 0.8, 0.1, 0.2], [30, 20, 5, 7], lab)
    assert study(tie, cur)["chosen"]["image_mode"] == "orb"          # a tie keeps orb


def test_instance_labels_by_hand():
    inst = np.array([[7, 7, -1], [3, 7, 12]])
    lab = instance_labels(inst)
    assert lab.tolist() == [[1, 1, -1], [0, 1, 2]]                 # contiguous, one label per instance
    assert instance_labels(np.full((2, 2), -1)).tolist() == [[-1, -1], [-1, -1]]


def test_instance_mask_scores_are_reported_not_chosen():
    """The ground-truth mask rows get their own AUC, and changing them moves no chosen threshold."""
    cur = OmegaConf.structured(VerifyConfig)
    lab = [True, True, False, False]
    df = pd.concat([_frames("image", [0.9, 0.8, 0.1, 0.2], [3, 9, 5, 7], lab),
                    _frames("object", [0.5, 0.6, 0.2, 0.1], np.nan, lab)])
    a = study(df.assign(sensor_instance=[0.1, 0.2, 0.3, 0.4] * 2), cur)
    b = study(df.assign(sensor_instance=[0.9, 0.8, 0.1, 0.2] * 2), cur)
    assert a["scores"]["object+text/instance masks"]["auc"] == 0.0
    assert b["scores"]["object+text/instance masks"]["auc"] == 1.0 and b["scores"]["image/instance masks"]["auc"] == 1.0
    assert a["chosen"] == b["chosen"] == study(df, cur)["chosen"]


# -- scan level ------------------------------------------------------------------------------------------

def test_scan_rates_first_and_best_by_hand():
    # positive scan A: frame 1 scores 0.6 on a wrong object, frame 3 scores 0.9 on the target
    # positive scan B: only frame 2 passes low thresholds (0.4, on target)
    # negative scans: best frames 0.5 and 0.2
    s_pos = np.array([[0.6, 0.1, 0.9], [0.1, 0.4, 0.0]])
    t_pos = np.array([[False, False, True], [False, True, False]])
    s_neg = np.array([[0.5, 0.1, 0.0], [0.2, 0.2, 0.1]])
    tpr, fpr = scan_rates(s_pos, t_pos, s_neg, [0.3, 0.7], "first")
    assert list(tpr) == [0.5, 0.5] and list(fpr) == [0.5, 0.0]     # at 0.3 A takes the wrong frame 1
    tpr, fpr = scan_rates(s_pos, t_pos, s_neg, [0.3, 0.7], "best")
    assert list(tpr) == [1.0, 0.5] and list(fpr) == [0.5, 0.0]
    # best over observed scores: 'best' 0.4 -> TPR 1, FPR .5 (bal .75) ties 0.6 -> (.5, 0) .75: the lower wins
    assert best_scan_threshold(s_pos, t_pos, s_neg, "best") == (0.4, 0.75, 1.0, 0.5)
    # 'first': 0.4 -> A takes its wrong frame 1, B hits: (.5, .5) .5; 0.6 -> A still wrong, B out: (0, 0) .5;
    # 0.9 -> A's first passing frame is the target: (.5, 0) .75
    assert best_scan_threshold(s_pos, t_pos, s_neg, "first") == (0.9, 0.75, 0.5, 0.0)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 31 - 1))
def test_scan_rates_match_a_loop(seed):
    rng = np.random.default_rng(seed)
    s_pos, s_neg = rng.integers(0, 6, (5, 4)).astype(float), rng.integers(0, 6, (3, 4)).astype(float)
    t_pos = rng.random((5, 4)) < 0.5
    for rule in ("first", "best"):
        for t in (0.0, 2.0, 4.5, 6.0):
            ok = []
            for s, h in zip(s_pos, t_pos):
                k = int(np.argmax(s >= t)) if rule == "first" else int(np.argmax(s))
                ok.append(bool((s >= t).any() and h[k]))
            tpr, fpr = scan_rates(s_pos, t_pos, s_neg, [t], rule)
            assert tpr[0] == pytest.approx(np.mean(ok))
            assert fpr[0] == pytest.approx(np.mean([(s >= t).any() for s in s_neg]))


def test_scan_matrix_orders_frames():
    rows = pd.DataFrame({"scan": [1, 0, 1, 0], "frame": [2, 2, 1, 1], "sensor": [4.0, 2.0, 3.0, np.nan],
                         "hit": [True, False, False, True]})
    sc, hit = scan_matrix(rows, "sensor", "hit", 2)
    assert sc.tolist() == [[-np.inf, 2.0], [3.0, 4.0]] and hit.tolist() == [[True, False], [False, True]]


# -- end to end on the tiny house -------------------------------------------------------------------------

TINY = ["scene=tiny", "perception=fast", "explore=fast", "nav.calibrate.max_goals=6", "nav.calibrate.pos_frames=2",
        "nav.calibrate.neg_instances=2", "runtime.progress=false"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("calibrate")
    argv = TINY + [f"out={root}", f"paths.artifacts={root / 'artifacts'}"]
    assert main(argv) == 0
    from pipeline.runner import compose

    cfg = compose([a for a in TINY if not a.startswith("out=")] + [f"paths.artifacts={root / 'artifacts'}"])
    return root, cfg


def test_tiny_calibration_structure(tiny):
    root, cfg = tiny
    res = json.loads((root / "verify_calibration.json").read_text())
    df = pd.read_parquet(root / "verify_calibration.parquet")
    assert (root / "verify_calibration.md").read_text().startswith("## Verifier calibration")
    assert res["houses"] == [0] and res["resolution"] == "80x60"
    s = res["study"]["scores"]
    assert set(s) == {"object/sensor", "text/sensor", "object+text/sensor", "image/embedding", "image/orb",
                      "object+text/instance masks", "image/instance masks"}
    assert set(res["study"]["scans"]) >= {"object+text/instance masks", "image/instance masks"}
    neg = res["study"]["scans"]["object+text/sensor"]["neg_pass_thresholds"]
    assert float(neg["0.5"]) <= float(neg["0.25"])                 # a stricter threshold lets fewer wrong scans pass
    assert res["study"]["chosen"]["image_mode"] in ("orb", "embedding")
    assert df["goal_id"].nunique() == 6
    rows = df[df["kind"] != "none"]
    per = res["per_house"]["0"]
    assert sum(v["pos"] for v in per.values()) == int(rows["positive"].sum())
    assert sum(v["neg_other"] + v["neg_room"] for v in per.values()) == int((~rows["positive"]).sum())
    assert (rows.groupby("goal_id")["positive"].sum() <= 2).all()
    assert (rows[rows["kind"] == "other"].groupby("goal_id").size() <= 2).all()
    img = rows[rows["modality"] == "image"]
    assert len(img) and img["orb_inliers"].notna().all() and rows.loc[rows["modality"] != "image", "orb_inliers"].isna().all()
    assert res["orb_keypoints"]["frames"]["n"] > 0 and res["orb_keypoints"]["pictures"]["n"] > 0
    # the numbers in the table are the ones recomputed from the per-frame scores
    ot = rows[rows["modality"].isin(["object", "text"])]
    assert s["object+text/sensor"]["auc"] == pytest.approx(
        roc_auc(ot.loc[ot["positive"], "sensor"], ot.loc[~ot["positive"], "sensor"]))


def test_tiny_scan_table_and_choice(tiny):
    """Scans: 12 frames each, 30 deg apart, the last facing the viewed instance; positives see a target,
    negatives never show one; the chosen thresholds and rule are the ones recomputed from the table."""
    root, cfg = tiny
    res = json.loads((root / "verify_calibration.json").read_text())
    sc = pd.read_parquet(root / "verify_calibration_scans.parquet")
    turns = int(cfg.nav.scan_turns)
    assert all(sorted(f) == list(range(1, turns + 1)) for f in sc.groupby("scan")["frame"].apply(list))
    assert (sc.groupby("scan")[["cam_x", "cam_z"]].nunique() == 1).all().all()          # in place
    per = sc.groupby("scan").agg(positive=("positive", "first"), vis=("target_frac", "max"))
    assert (per.loc[~per["positive"], "vis"] < cfg.nav.calibrate.min_visible_frac).all() and (~per["positive"]).any()
    last = sc[sc["frame"] == turns]
    assert (last.loc[last["positive"], "target_frac"] >= cfg.nav.calibrate.min_visible_frac).all()
    assert (sc.groupby(["goal_id", "positive"])["scan"].nunique() <= 2).all()
    ch, sres = res["study"]["chosen"], res["study"]["scans"]
    ot = sc[sc["modality"].isin(["object", "text"])]
    rule = ch["scan_decision"]
    s_pos, t_pos = scan_matrix(ot[ot["positive"]], "sensor", "sensor_on_target", turns)
    s_neg, _ = scan_matrix(ot[~ot["positive"]], "sensor", "sensor_on_target", turns)
    t, bal, _, _ = best_scan_threshold(s_pos, t_pos, s_neg, rule)
    assert ch["text_threshold"] == t and sres["object+text/sensor"][rule]["balanced_accuracy"] == pytest.approx(bal)
    other = "first" if rule == "best" else "best"
    img = f"image/{ch['image_mode']}"
    mean = {r: np.mean([sres[g][r]["balanced_accuracy"] for g in ("object+text/sensor", img)]) for r in (rule, other)}
    assert mean[rule] > mean[other] or (rule == "first" and mean[rule] == mean[other])
    assert res["study"]["chosen_per_frame"]["text_threshold"] == res["study"]["scores"]["object+text/sensor"]["threshold"]


def test_tiny_positives_score_higher_on_some_score(tiny):
    root, _ = tiny
    rows = pd.read_parquet(root / "verify_calibration.parquet")
    rows = rows[rows["kind"] != "none"]
    gaps = []
    for mod, col in (("object", "sensor"), ("text", "sensor"), ("image", "sensor"), ("image", "orb_inliers")):
        d = rows[rows["modality"] == mod]
        if d["positive"].any() and (~d["positive"]).any():
            gaps.append(d.loc[d["positive"], col].mean() - d.loc[~d["positive"], col].mean())
    assert max(gaps) > 0


def test_tiny_scores_are_the_verifiers_and_labels_hold(tiny):
    """Replay recorded frames (the simulator is deterministic) and score them with a fresh Verifier and fresh
    perception backends: the same numbers. Positives show the viewed target; negatives show no target pixel."""
    from pipeline.eval.localize import encode_goals
    from pipeline.nav.verify import GoalQuery, Verifier
    from pipeline.perception import build_encoder, build_segmenter
    from pipeline.runner import run_target

    root, cfg = tiny
    rows = pd.read_parquet(root / "verify_calibration.parquet")
    goals_art = run_target(cfg, "goals", report=lambda s: None)["goals"]
    goals = goals_art.table("goals").set_index("goal_id")
    gimg = goals_art.zarr("goal_images")
    checked = set()
    for _, r in rows[rows["kind"].isin(["target", "other"])].iterrows():
        key = (r["modality"], r["kind"])
        if key in checked:
            continue
        checked.add(key)
        obs, sim = replay_view(cfg, r["cam_x"], r["cam_z"], int(r["viewed_instance"]))
        g = goals.loc[r["goal_id"]]
        targets = [int(i) for i in g["instance_ids"]]
        if r["kind"] == "target":
            assert (obs.instance == int(r["viewed_instance"])).mean() >= cfg.nav.calibrate.min_visible_frac
            assert int(r["viewed_instance"]) in targets
        else:
            assert not np.isin(obs.instance, targets).any()
        seg, enc = build_segmenter(cfg.perception, intrinsics=sim.intrinsics), build_encoder(cfg.perception)
        one = goals.reset_index().loc[lambda d: d["goal_id"] == r["goal_id"]]
        emb = encode_goals(one, gimg, enc, str(cfg.localize.object_template)).embedding[0]
        pic = np.asarray(gimg["rgb"][int(g["image_index"])]) if r["modality"] == "image" else None
        q = GoalQuery(r["goal_id"], r["modality"], emb, pic)
        if r["modality"] == "image":
            for mode, col in (("orb", "orb_inliers"), ("embedding", "sensor")):
                v = Verifier(seg, enc, OmegaConf.merge(cfg.nav.verify, {"image_mode": mode}))
                assert v.check(obs.rgb, obs.depth, q).score == r[col]
        else:
            assert Verifier(seg, enc, cfg.nav.verify).check(obs.rgb, obs.depth, q).score == r["sensor"]
        gt = Verifier(seg, enc, cfg.nav.verify).score_masks(obs.rgb, obs.depth, instance_labels(obs.instance), emb, 0.0)
        assert gt.score == r["sensor_instance"]
    assert {("object", "target"), ("image", "target"), ("image", "other")} <= checked


# -- refused input --------------------------------------------------------------------------------------

@pytest.mark.parametrize("arg, words", [("houses=1000", ["1000", "dev"]), ("houses=3,1500", ["1500", "dev"]),
                                        ("houses=two", ["houses", "seeds"])])
def test_non_dev_or_bad_houses_one_line(arg, words, capsys, tmp_path):
    assert main([arg, f"out={tmp_path}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: calibrate:") and all(w in err[0] for w in words)
    assert not list(tmp_path.iterdir())                                 # nothing written


def test_bad_calibrate_value_one_line(capsys, tmp_path):
    assert main(["scene=tiny", "nav.calibrate.dist_min_m=2.0", "nav.calibrate.dist_max_m=1.0", f"out={tmp_path}",
                 f"paths.artifacts={tmp_path / 'a'}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dist_min_m" in err[0] and not (tmp_path / "verify_calibration.json").exists()


def test_non_dev_seed_exit_2_from_the_command_line(tmp_path):
    p = subprocess.run([sys.executable, "-m", "pipeline.nav.calibrate", "houses=1234", f"out={tmp_path}"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and "1234" in p.stderr and "Traceback" not in p.stderr


# -- the published study and the shipped thresholds --------------------------------------------------------

def _overrides(cfg: dict) -> dict:
    """{key: value} of a study configuration's ``nav.verify.*`` overrides (numbers as float, true / false as bool)."""
    out = {}
    for o in cfg["overrides"]:
        k, v = o.split("=", 1)
        out[k.rsplit(".", 1)[-1]] = v == "true" if v in ("true", "false") else float(v)
    return out


def test_the_threshold_study_points_are_the_published_calibration():
    """conf/tune/nav/verify.yaml's per-frame and scan-fpr-50 points are read off verify_calibration.json."""
    from pipeline.eval.tune_nav import load_nav_study

    cal = json.loads((ROOT / "benchmarks/results/verify_calibration.json").read_text())["study"]
    per = {c["name"]: _overrides(c) for c in load_nav_study("verify")["configs"]}
    pf = cal["chosen_per_frame"]
    assert per["per-frame"] == {"text_threshold": pf["text_threshold"], "image_threshold": pf["image_threshold"]}
    assert per["per-frame-gated"] == {**per["per-frame"], "frame_gate": True}
    neg = {g: cal["scans"][g]["neg_pass_thresholds"]["0.5"] for g in ("object+text/sensor", "image/embedding")}
    assert per["scan-fpr-50"] == {"text_threshold": neg["object+text/sensor"], "image_threshold": neg["image/embedding"]}


def test_the_shipped_thresholds_are_the_published_study_choice():
    """conf/nav/default.yaml (and VerifyConfig) hold the thresholds of the configuration tune_nav_verify.json selected."""
    from pipeline.eval.tune_nav import load_nav_study
    from pipeline.runner import compose

    res = json.loads((ROOT / "benchmarks/results/tune_nav_verify.json").read_text())
    assert [c["name"] for c in res["study"]["configs"]] == [c["name"] for c in load_nav_study("verify")["configs"]]
    chosen = {**res["nav_defaults"]["verify"],
              **_overrides(next(c for c in res["study"]["configs"] if c["name"] == res["selected"]))}
    for v in (compose([]).nav.verify, OmegaConf.structured(VerifyConfig)):
        for key in ("rule", "frame_gate", "text_threshold", "image_threshold", "image_mode", "gate_m"):
            assert v[key] == chosen[key], key
