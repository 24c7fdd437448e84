"""The dev-house navigation study (`make tune-nav`): its rules, the selection rule, the summary reader,
refused input, and (slow) a two-configuration run on a tiny dev house."""

import json

import pytest
from omegaconf import OmegaConf

from pipeline.errors import UserError
from pipeline.eval import tune_nav
from pipeline.eval.tune_nav import check_nav_study, config_result, load_nav_study, main, select
from pipeline.runner import compose


def study(**over):
    s = {"scene": "eval_house", "houses": [2, 3], "episodes": 1, "methods": ["lagmemo", "vlmaps"], "budget": 2,
         "selection": "x", "configs": [{"name": "a", "overrides": []}, {"name": "b", "overrides": ["nav.top_k=3"]}]}
    s.update(over)
    return s


SHIPPED = sorted(p.stem for p in tune_nav.STUDIES.glob("*.yaml"))


def test_the_shipped_studies_follow_the_rules_and_share_their_protocol():
    assert {"verify", "planner"} <= set(SHIPPED)
    studies = [load_nav_study(n) for n in SHIPPED]
    for s in studies:
        assert all(0 <= h < 1000 for h in s["houses"]) and len(s["configs"]) == s["budget"]
        assert sum(1 for c in s["configs"] if not c["overrides"]) == 1
    for k in ("scene", "houses", "episodes", "selection"):
        assert len({str(s[k]) for s in studies}) == 1, k
    # the same verifying methods everywhere; a study may add a method that does not verify (a reference whose
    # result the configurations cannot change, e.g. lagmemo_noverify for the verification gain)
    methods = compose([]).nav.methods
    verifying = [tuple(m for m in s["methods"] if methods[m].verify) for s in studies]
    assert len(set(verifying)) == 1 and all(m in methods for s in studies for m in s["methods"])


@pytest.mark.parametrize("over, words", [
    ({"houses": [2, 1003]}, "1003"), ({"budget": 3}, "budget"),
    ({"configs": [{"name": "a", "overrides": ["x=1"]}, {"name": "b", "overrides": ["y=1"]}]}, "default"),
    ({"configs": [{"name": "a", "overrides": []}, {"name": "a", "overrides": ["y=1"]}]}, "repeat"),
    ({"configs": [{"name": False, "overrides": []}, {"name": "a", "overrides": ["y=1"]}]}, "strings"),
    ({"episodes": 0}, "episodes")])
def test_rule_breaks_are_refused(over, words):
    with pytest.raises(UserError, match=words):
        check_nav_study(study(**over))
    with pytest.raises(UserError, match="missing"):
        check_nav_study({k: v for k, v in study().items() if k != "methods"})


def test_selection_highest_mean_ties_to_the_earlier():
    assert select([{"name": "a", "mean_sr": 0.2}, {"name": "b", "mean_sr": 0.3}, {"name": "c", "mean_sr": 0.1}]) == "b"
    assert select([{"name": "a", "mean_sr": 0.2}, {"name": "b", "mean_sr": 0.2}]) == "a"


def _summary(sr_l, sr_v):
    def row(m, mod, v):
        return {"method": m, "modality": mod, "n_subtasks": 40, "success": {"value": v}, "spl": {"value": v / 2}}
    pooled = [row("lagmemo", "average", sr_l), row("vlmaps", "average", sr_v), row("lagmemo", "object", 0.5),
              row("frontier", "average", 0.9)]
    per_house = [{"house": 2, "method": "lagmemo", "modality": "average", "success": sr_l},
                 {"house": 2, "method": "frontier", "modality": "average", "success": 0.9}]
    return {"pooled": pooled, "per_house": per_house}


def test_config_result_reads_the_average_rows_of_the_studied_methods():
    r = config_result(_summary(0.2, 0.4), ["lagmemo", "vlmaps"])
    assert r["sr"] == {"lagmemo": 0.2, "vlmaps": 0.4} and r["mean_sr"] == pytest.approx(0.3)
    assert r["spl"]["vlmaps"] == 0.2 and r["sr_by_modality"]["lagmemo"] == {"object": 0.5}
    assert r["per_house"] == {"lagmemo": {"2": 0.2}}                       # frontier is not studied here
    with pytest.raises(UserError, match="oracle"):
        config_result(_summary(0.2, 0.4), ["lagmemo", "oracle"])


def test_unknown_study_and_configuration_one_line(capsys, tmp_path):
    assert main(["study=nope", f"out={tmp_path}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0] and "verify" in err[0]
    assert main(["only=zzz", f"out={tmp_path}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "zzz" in err[0] and not list(tmp_path.iterdir())


@pytest.mark.slow
def test_two_configurations_on_a_tiny_dev_house(tmp_path, monkeypatch):
    """The whole path on dev house 1 (quick settings, nav=fast, two subtasks): both configurations run, the
    report names the selected one, and a threshold nobody can pass changes what the agent does."""
    d = tmp_path / "studies"
    d.mkdir()
    s = study(houses=[1], methods=["lagmemo", "frontier"],
              configs=[{"name": "default", "overrides": []},
                       {"name": "strict", "overrides": ["nav.verify.text_threshold=2.0", "nav.verify.image_threshold=2.0"]}])
    (d / "tiny.yaml").write_text(OmegaConf.to_yaml(s))
    monkeypatch.setattr(tune_nav, "STUDIES", d)
    quick = list(OmegaConf.load(tune_nav.REPO / "conf" / "tune" / "quick.yaml").overrides)
    out = tmp_path / "out"
    rc = main(["study=tiny", f"out={out}", *quick, "nav=fast", "nav.max_subtasks=2", "eval.evaluate.n_boot=200",
               f"paths.artifacts={tmp_path / 'art'}", "runtime.progress=false"])
    assert rc == 0
    j = json.loads((out / "tune_nav_tiny.json").read_text())
    assert [r["name"] for r in j["results"]] == ["default", "strict"] and j["selected"] in ("default", "strict")
    assert all(r["n_subtasks"] == {"lagmemo": 2, "frontier": 2} for r in j["results"])
    assert (out / "tune_nav_tiny" / "strict" / "evaluation_nav.md").exists()
    assert "(selected)" in (out / "tune_nav_tiny.md").read_text()


@pytest.mark.parametrize("name", ["onsite", "planner", "return", "unstick", "memory", "follow"])
def test_the_defaults_hold_each_published_selection(name):
    """A published study's selected configuration, applied to today's defaults, changes nothing: its choice
    is the default (the rule, the budget return, the planner margin)."""
    from pipeline.studies import RESULTS_DIR

    f = RESULTS_DIR / f"tune_nav_{name}.json"
    assert f.is_file(), f"{f} is tracked: the defaults are tied to it"
    d = json.loads(f.read_text())
    chosen = next(c for c in d["study"]["configs"] if c["name"] == d["selected"])
    assert compose(list(chosen["overrides"])).nav == compose([]).nav, (d["selected"], chosen["overrides"])
