"""The sensor ladder: its rule on hand-made rung results, its configuration, and the training data of the
new mask and caption sources (train houses only; held-out vocabulary kept)."""

import numpy as np
import pytest

from pipeline.perception import ladder as L
from pipeline.perception.train_tinyvlm import load_config


def _rung(top1, syn, img, auc, train_s=100.0, perceive_s=20.0):
    return {"card": {"top1": top1, "synonym_top1_query_words": syn, "image_goal_top1": img},
            "auc": {"object": auc, "text": auc, "image": auc}, "seconds_train": train_s, "perceive_s": perceive_s}


def test_objective_is_the_mean_of_the_four_figures():
    assert L.objective(_rung(60, 40, 70, 0.7)) == pytest.approx((60 + 40 + 70 + 70) / 4)


def test_a_rung_is_kept_only_with_enough_gain_within_budget():
    budget = {"train_s": 1000, "perceive_s": 60}
    base = _rung(60, 40, 70, 0.70)                  # objective 60
    small = _rung(60.5, 40.5, 70.5, 0.705)          # +0.5: below min_gain
    big = _rung(64, 44, 74, 0.74)                   # +4
    slow = _rung(80, 60, 90, 0.90, train_s=5000)    # would win, but trains too long
    sluggish = _rung(80, 60, 90, 0.90, perceive_s=90)
    assert L.decide([base, small, big, slow, sluggish], 1.0, budget) == [True, False, True, False, False]
    # the comparison is with the last KEPT rung: after a dropped rung the bar stays where it was
    nearly = _rung(64.6, 44.6, 74.6, 0.746)         # +0.6 over big
    assert L.decide([base, big, small, nearly], 1.0, budget) == [True, True, False, False]
    assert L.decide([base, small], 0.0, budget) == [True, True]


def test_the_shipped_ladder_is_on_dev_houses_and_every_rung_is_a_valid_training_config():
    lad = L.load_ladder()
    from pipeline.world.splits import SPLITS

    assert all(int(h) in SPLITS["dev"] for h in lad["houses"])
    over = []
    for r in lad["rungs"]:
        over = over + list(r.get("overrides", []))
        load_config(over)                             # raises on a bad key or value
    assert lad["rungs"][0]["name"] == "base" and not lad["rungs"][0]["overrides"]
    names = [r["name"] for r in lad["rungs"]]
    assert all(r["requires"] in names[:i] for i, r in enumerate(lad["rungs"]) if r.get("requires"))


def test_the_ladder_refuses_unknown_options_and_rungs(capsys):
    assert L.main(["houses=1000"]) == 2                  # not an option of the ladder
    assert "unknown option" in capsys.readouterr().err
    assert L.main(["rungs=nope"]) == 2
    assert "unknown rung" in capsys.readouterr().err


def test_paraphrase_captions_keep_the_held_out_vocabulary():
    """The ladder's extra caption templates against the text-goal family (the held-out vocabulary test's rules)."""
    from tests.perception import test_heldout_vocabulary as H
    from pipeline.world import goals as G
    from pipeline.world.text_stats import mentions

    lad = L.load_ladder()
    tpl = next(r for r in lad["rungs"] if r["name"] == "paraphrases")
    tc = load_config(tpl["overrides"])
    assert len(tc.templates) > len(load_config([]).templates)
    goal = {H._skeleton(t) for t in G.TEXT_TEMPLATES}
    for t in tc.templates:
        assert H._skeleton(t) not in goal
        fixed = " ".join(w for w in H._skeleton(t).split() if w != "X")
        if len(fixed.split()) >= 2:
            assert not any(fixed in H._skeleton(g) for g in G.TEXT_TEMPLATES), t
        m = mentions(t.format(category="chair", colour="red", material="wooden", room="kitchen"))
        assert not m["relation"] and not m["size"], t
    strings = [s for b in H.caption_strings(H._all_fields(), tc, H.HashText()) for s in b]
    for u in H.UNSEEN:
        assert not any(H._names(s, u) for s in strings), u


def test_segmenter_mask_samples_come_from_train_houses_and_are_labelled_by_their_instance():
    from pipeline.perception.train_tinyvlm import build_dataset
    from pipeline.world.splits import SPLITS

    tc = load_config(["mask_source=both", "n_houses=1"])
    seeds = SPLITS["train"].take(1)
    rendered = {}
    both = build_dataset(seeds, tc, 6, 1, progress=False, rendered=rendered)
    gt = build_dataset(seeds, load_config(["n_houses=1"]), 6, 1, progress=False, rendered=rendered)
    assert len(rendered) == 1                                             # one render serves both sources
    assert len(both["gid"]) > len(gt["gid"])                              # the segmenter's masks are added ...
    assert set(np.unique(both["gid"] // 10_000)) == set(seeds)           # ... from the train house only
    assert set(np.unique(both["gid"])) >= set(np.unique(gt["gid"]))       # the ground-truth samples stay
    fields = dict(zip(gt["gid"], gt["fields"]))
    assert all(fields.get(g, f) == f for g, f in zip(both["gid"], both["fields"]))   # same instance, same caption


def test_the_card_on_segmenter_masks_scores_each_mask_as_its_majority_instance():
    from pipeline.perception.sensor_card import observations
    from tests.perception import synth

    rgb, d, inst = synth.frame()

    class Exact:                     # a segmenter that returns the instances themselves (ids 0..5 -> labels)
        def segment_with_scores(self, rgb, depth):
            return inst.astype(np.int16), None

    class Half:                      # ... and one that merges the two chairs (3 and 5) with the wall behind them
        def segment_with_scores(self, rgb, depth):
            s = inst.astype(np.int16).copy()
            s[np.isin(inst, [0, 3, 5])] = 0
            return s, None

    class Enc:
        name, reads_instance_buffer = "stub", False

        def encode_masks(self, rgb, labels, instance=None, depth=None):
            assert instance is None
            return np.eye(8, dtype=np.float32)[: int(labels.max()) + 1]

    R, D, I = rgb[None], d[None], inst[None]
    gt = observations(R, D, I, Enc(), 1, 20, progress=False)
    ex = observations(R, D, I, Enc(), 1, 20, progress=False, segmenter=Exact())
    assert sorted(gt["ids"].tolist()) == sorted(ex["ids"].tolist()) == [0, 1, 2, 3, 4, 5]
    half = observations(R, D, I, Enc(), 1, 20, progress=False, segmenter=Half())
    assert 3 not in half["ids"] and 5 not in half["ids"] and 0 in half["ids"]   # the merged mask is the wall's


def test_the_published_ladder_resumes_and_its_choice_is_the_shipped_training_config():
    """The ladder's recorded rungs are what its YAML would train (so a rerun resumes instead of retraining),
    and the training config that ships is the configuration the ladder chose."""
    import json
    from dataclasses import asdict

    from pipeline.config import resolve_path

    res = json.loads(resolve_path("benchmarks/results/sensor_ladder.json").read_text())
    lad = L.load_ladder()
    base = json.loads(json.dumps(asdict(load_config(lad["base"]))))
    assert res["rungs"][0]["name"] == "base" and res["rungs"][0]["config"] == base
    chosen = next(r for r in res["rungs"] if r["name"] == res["chosen"])
    assert chosen["config"] == json.loads(json.dumps(asdict(load_config([]))))
    assert res["kept"] == L.decide(res["rungs"], lad["rule"]["min_gain"], lad["rule"]["budget"])


def test_the_previous_weights_stay_selectable():
    import json

    from pipeline.config import resolve_path
    from pipeline.perception.config import TinyVLMConfig
    from pipeline.perception.tinyvlm import TinyVLMEncoder

    card = json.loads(resolve_path("pipeline/perception/weights/tinyvlm_w24.json").read_text())
    old = TinyVLMEncoder(TinyVLMConfig(weights=card["weights"], weights_sha256=card["sha256"]))
    new = TinyVLMEncoder(TinyVLMConfig())
    assert old.model.width == 24 and new.model.width == 48 and old.model.in_ch == 4 and new.model.in_ch == 8
    assert card["sha256"] != TinyVLMConfig().weights_sha256


def test_new_limits_how_many_rungs_train_and_a_rerun_resumes(tmp_path, monkeypatch, capsys):
    """``new=1`` trains one rung without a recorded result and leaves the rest pending; the next run reuses
    it and trains the following one. The training and the measurements are stubbed (the bookkeeping is
    under test)."""
    import json
    from dataclasses import asdict

    lad = {"scene": "eval_house", "houses": [2], "card_stride": 2, "perceive": False, "reference": False,
           "base": [], "overrides": [], "rule": {"text": "t", "min_gain": 1.0, "budget": {"train_s": 10, "perceive_s": 60}},
           "rungs": [{"name": "base", "overrides": []}, {"name": "a", "overrides": ["epochs=2"]},
                     {"name": "b", "overrides": ["width=8"]}], "not_run": []}
    trained = []

    def fake_rung(name, tc, lad_, frames, rendered, root):
        trained.append(name)
        return {"name": name, "config": asdict(tc), "seconds_train": 1.0, "ms_per_mask": 1.0, "perceive_s": None,
                "load_before": [0.0, 0.0, 0.0], "auc": {"object": 0.5, "text": 0.5, "image": 0.5},
                "card": {"top1": 50.0 + len(trained), "synonym_top1_query_words": 50.0, "image_goal_top1": 50.0,
                         "image_goal_chance": 40.0}}

    monkeypatch.setattr(L, "load_ladder", lambda: lad)
    monkeypatch.setattr(L, "VerifierFrames", lambda *a, **k: None)
    monkeypatch.setattr(L, "run_rung", fake_rung)
    assert L.main([f"out={tmp_path}", "new=1"]) == 0
    res = json.loads((tmp_path / "sensor_ladder.json").read_text())
    assert trained == ["base"] and [r["name"] for r in res["rungs"]] == ["base"] and res["pending"] == ["a", "b"]
    assert L.main([f"out={tmp_path}", "new=1"]) == 0
    res = json.loads((tmp_path / "sensor_ladder.json").read_text())
    assert trained == ["base", "a"] and [r["name"] for r in res["rungs"]] == ["base", "a"] and res["pending"] == ["b"]
    assert L.main([f"out={tmp_path}", "new=two"]) == 2
    assert "whole number" in capsys.readouterr().err
