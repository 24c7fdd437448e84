"""The on-site study's offline part on hand-made visits: the recomputed score is the verifier's, the
list decision is the policy's, and the selection rule picks what separates right from wrong."""

import numpy as np
import pytest
from omegaconf import OmegaConf

from pipeline.camera import Intrinsics
from pipeline.nav.config import VerifyConfig
from pipeline.nav.onsite_study import Visit, auc_by_modality, decide_lists, decision_value, select, visit_score
from pipeline.nav.verify import FrameMasks, GoalQuery, Hypothesis, ObjectVerifier

E = np.eye(4, dtype=np.float32)
BASE = {"gate_m": 0.8, "pick": "best", "fusion": "mean", "distractor_weight": 1.0, "image_distractor_weight": 0.0,
        "same_label_cos": 0.8, "view_m": 2.5, "look_turns": 1, "image_query": "whole"}


def unit(v):
    v = np.asarray(v, np.float32)
    return v / np.linalg.norm(v)


def frame(feats, centres, source="face", dist=1.0):
    return (np.asarray(feats, np.float32), np.asarray(centres, float), np.ones(len(feats), bool), source, dist)


def test_visit_score_matches_the_verifier_on_the_same_frames():
    """The study's offline score of recorded frames equals ObjectVerifier's hypothesis score."""
    rng = np.random.default_rng(0)
    cfg = OmegaConf.structured(VerifyConfig)
    cfg.distractors = ["a", "b"]
    names = {"a": E[1], "b": unit([0, 1, 1, 0])}

    class Enc:
        def encode_text(self, t):
            return np.stack([names[x] for x in t])

    ver = ObjectVerifier(None, Enc(), cfg, Intrinsics(8, 6, 4.0, 4.0, 3.5, 2.5))
    goal = GoalQuery("g", "object", E[0])
    cand = np.array([1.0, 0.5, 2.0])
    hyp, frames = Hypothesis(cand), []
    for k in range(3):
        F = np.stack([unit(rng.normal(size=4)) for _ in range(3)])
        C = np.array([[1.1, 0.5, 2.0], [1.0, 0.5, 2.6], [3.0, 0.5, 2.0]])     # two gated, one far
        ver.observe(hyp, FrameMasks(F, C, np.ones(3, bool), [np.zeros((1, 3))] * 3, np.zeros(3)), goal, "face")
        frames.append(frame(F, C))
    v = Visit(0, "g", "object", "lagmemo", 1, cand, 0.0, True, True, frames)
    gv = ver.goal_vectors(goal)
    settings = {k: cfg[k] for k in BASE if k in cfg}                 # the verifier's own (default) settings
    settings.update(distractor_weight=cfg.distractor_weight.object, image_distractor_weight=cfg.distractor_weight.image)
    assert visit_score(v, gv.query, gv.distractors, settings) == pytest.approx(ver.onsite_score(hyp, goal), abs=1e-5)
    for fusion in ("mean", "score_mean"):
        cfg.fusion = fusion
        assert visit_score(v, gv.query, gv.distractors, {**settings, "fusion": fusion}) == \
            pytest.approx(ver.onsite_score(hyp, goal), abs=1e-5)


def test_visit_score_respects_view_range_look_turns_and_gate():
    good, bad = unit([1, 0, 0, 0]), unit([0, 1, 0, 0])
    frames = [frame([bad], [[0, 0, 2.0]], "approach", 2.0), frame([good], [[0, 0, 2.0]], "look", 1.0),
              frame([good], [[1.0, 0, 2.0]], "face", 1.0)]
    v = Visit(0, "g", "object", "lagmemo", 1, np.array([0.0, 0.0, 2.0]), 0.0, True, True, frames)
    q, d = E[0], np.zeros((0, 4), np.float32)
    s = {**BASE, "distractor_weight": 0.0}
    assert visit_score(v, q, d, {**s, "view_m": 2.5, "look_turns": 1}) == pytest.approx(unit([1, 1, 0, 0]) @ q)
    assert visit_score(v, q, d, {**s, "view_m": 1.5, "look_turns": 1}) == pytest.approx(1.0)
    assert visit_score(v, q, d, {**s, "view_m": 1.5, "look_turns": 0}) == float("-inf")       # face frame not gated
    assert visit_score(v, q, d, {**s, "view_m": 1.5, "look_turns": 0, "gate_m": 1.2}) == pytest.approx(1.0)


def lists_of(spec):
    """visits from {(goal, method): [(right, combined), ...]} in rank order."""
    visits, comb = [], []
    for (g, m), cands in spec.items():
        for k, (right, c) in enumerate(cands):
            visits.append(Visit(0, g, "object", m, k + 1, np.zeros(3), 0.0, right, c is not None))
            comb.append(-np.inf if c is None else c)
    return visits, np.array(comb)


def test_decide_lists_is_the_policy_rule():
    visits, comb = lists_of({("g1", "lagmemo"): [(False, 0.2), (True, 0.7), (False, 0.9)],   # first pass: rank 2
                             ("g2", "lagmemo"): [(False, 0.46), (True, 0.3)],               # best visited within floor
                             ("g3", "lagmemo"): [(True, 0.1), (False, None)],               # none
                             ("g1", "vlmaps"): [(False, None), (True, 0.8)]})                # unreached skipped
    out = decide_lists(visits, comb, {"object": 0.5, "text": 0.5, "image": 0.5}, 0.05).set_index(["goal_id", "method"])
    assert out.loc[("g1", "lagmemo"), "accepted"] == 2 and out.loc[("g1", "lagmemo"), "right"]
    assert out.loc[("g2", "lagmemo"), "accepted"] == 1 and not out.loc[("g2", "lagmemo"), "right"]
    assert out.loc[("g3", "lagmemo"), "accepted"] == -1
    assert out.loc[("g1", "vlmaps"), "accepted"] == 2
    val = decision_value(out.reset_index())
    assert val == pytest.approx(np.mean([1 / 3 + 0.1 * 1 / 3, 1.0]))


def test_selection_prefers_the_gate_that_separates_right_from_wrong():
    """Right candidates have a matching object 0.7 m away and a mismatching one at the candidate; wrong
    candidates only the mismatching one: a 0.5 m gate keeps only the mismatching one (AUC 0.5), 0.8 m sees
    the match (AUC 1). The threshold then accepts right candidates only."""
    good, bad = unit([1, 0.2, 0, 0]), unit([0.2, 1, 0, 0])
    visits, queries = [], {}
    for i in range(12):
        right = i % 2 == 0
        fr = [frame([bad, good] if right else [bad, bad], [[0, 0, 2.0], [0.7, 0, 2.0]])]
        visits.append(Visit(0, f"g{i}", "object", "lagmemo", 1, np.array([0.0, 0.0, 2.0]), 0.0, right, True, fr))
        queries[(f"g{i}", 0)] = (E[0], None)
    start = {**BASE, "gate_m": 0.5, "distractor_weight": 0.0}
    auc = auc_by_modality(visits, np.array([visit_score(v, E[0], np.zeros((0, 4)), start) for v in visits]))
    assert auc["object"] == pytest.approx(0.5)
    res = select(visits, queries, np.zeros((0, 4), np.float32), start)
    assert res["settings"]["gate_m"] == 0.8
    lists = res["lists"]
    assert lists["right"].sum() == 6 and (lists["accepted"] > 0).sum() == 6      # every right one, no wrong one


def test_study_refuses_test_houses(capsys):
    from pipeline.nav.onsite_study import main

    assert main(["houses=1000"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dev houses only" in err[0]
    assert main(["houses=2", "start_m=far"]) == 2


def test_the_shipped_verifier_settings_are_the_published_study_choice():
    """conf/nav/default.yaml (and VerifyConfig) hold what the dev-house study selected (onsite_study.json)."""
    import json

    from pipeline.config import resolve_path
    from pipeline.runner import compose

    sel = json.loads(resolve_path("benchmarks/results/onsite_study.json").read_text())["settings"]
    for v in (compose([]).nav.verify, OmegaConf.structured(VerifyConfig)):
        for key in ("gate_m", "pick", "fusion", "same_label_cos", "view_m", "look_turns", "image_query",
                    "memory_weight", "floor_margin"):
            assert v[key] == sel[key], key
        assert (v.distractor_weight.object, v.distractor_weight.text, v.distractor_weight.image) == \
            (sel["distractor_weight"], sel["distractor_weight"], sel["image_distractor_weight"])
        assert {m: v.accept[m] for m in ("object", "text", "image")} == sel["accept"]
