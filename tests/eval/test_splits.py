"""The house seed split table: code = docs, no default config or tuning study touches a test house,
evaluation houses come from the test split and vary in size."""

import re
from pathlib import Path

import pytest

from pipeline.errors import UserError
from pipeline.eval.evaluate import evaluation_seeds, multirun_command
from pipeline.eval.tune import STUDIES, check_study, load_study
from pipeline.runner import compose
from pipeline.world.house import generate_house, house_size
from pipeline.world.splits import SPLITS, default_seeds, split_of

ROOT = Path(__file__).resolve().parents[2]
STUDY_FILES = sorted(p for p in STUDIES.glob("*.yaml") if p.stem != "quick")


def _docs_table() -> dict:
    """The split rows of docs/evaluation.md: | name | start - stop-1 | ... |."""
    text = (ROOT / "docs" / "evaluation.md").read_text()
    rows = re.findall(r"^\|\s*(train|dev|test)\s*\|\s*([\d ]+?)\s*-\s*([\d ]+?)\s*\|", text, re.M)
    return {n: (int(a.replace(" ", "")), int(b.replace(" ", "")) + 1) for n, a, b in rows}


def test_docs_table_equals_code_table():
    assert _docs_table() == {n: (r.start, r.stop) for n, r in SPLITS.items()}


def test_splits_are_disjoint_and_named():
    assert split_of(0) == "dev" and split_of(999) == "dev" and split_of(1000) == "test"
    assert split_of(1999) == "test" and split_of(100000) == "train"
    with pytest.raises(ValueError):
        split_of(5000)
    assert default_seeds("test", 13) == list(range(1000, 1013))


def test_no_default_scene_config_uses_a_test_house():
    for p in sorted((ROOT / "conf" / "scene").glob("*.yaml")):
        sc = compose([f"scene={p.stem}"]).scene
        if sc.kind == "procedural":
            assert split_of(int(sc.seed)) == "dev", f"{p.name}: seed {sc.seed}"


def test_no_fixed_override_outside_evaluate_names_a_test_house():
    # every scene.seed=N written into configs, the Makefile or benchmarks must be a dev (or train) seed
    files = [*ROOT.glob("conf/**/*.yaml"), ROOT / "Makefile", *ROOT.glob("benchmarks/*.py")]
    for f in files:
        for s in re.findall(r"scene\.seed=(\d+)", f.read_text()):
            assert split_of(int(s)) != "test", f"{f}: scene.seed={s}"


@pytest.mark.parametrize("path", STUDY_FILES, ids=lambda p: p.stem)
def test_tuning_studies_use_dev_houses_only(path):
    study = load_study(path.stem)
    assert all(split_of(h) == "dev" for h in study["houses"])


def test_tuning_studies_have_equal_budgets():
    studies = [load_study(p.stem) for p in STUDY_FILES]
    assert {s["method"] for s in studies} == {"lagmemo", "vlmaps"}
    for key in ("houses", "budget", "metric", "selection", "per_modality_selection", "scene"):
        assert len({str(s[key]) for s in studies}) == 1, key


def test_a_study_with_a_test_house_or_wrong_budget_is_rejected():
    good = load_study("vlmaps")
    with pytest.raises(UserError, match="dev"):
        check_study({**good, "houses": [2, 1003]})
    with pytest.raises(UserError, match="budget"):
        check_study({**good, "budget": 9})
    with pytest.raises(UserError, match="paper"):
        check_study({**good, "configs": good["configs"][::-1]})
    with pytest.raises(UserError, match="today's default"):
        check_study({**good, "configs": [c if c["overrides"] else {"name": "x", "overrides": ["a=1"]}
                                         for c in good["configs"]]})


def test_tuning_studies_start_from_the_paper_and_cover_the_untested_options():
    lag, vlm = load_study("lagmemo"), load_study("vlmaps")
    assert lag["configs"][0]["name"] == vlm["configs"][0]["name"] == "paper" and lag["budget"] == vlm["budget"]
    paper = set(lag["configs"][0]["overrides"])
    assert {"memory.codebook.k1=32", "memory.codebook.k2=5", "localize.lagmemo.nms_radius=0.0"} <= paper
    changed = {o.split("=")[0] for c in lag["configs"][1:] for o in set(c["overrides"]) - paper}
    # association views, k2 and the distance are re-tested from the paper start
    assert {"memory.association.frame_stride", "memory.codebook.k2", "memory.association.distance"} <= changed
    assert "localize.vlmaps.mode=labels" in vlm["configs"][0]["overrides"]
    for s in (lag, vlm):
        cfgs = [c["overrides"] for c in s["configs"]]
        for o in cfgs:
            compose(["scene=eval_house", "scene.seed=2", *o])          # every override composes


def test_evaluation_uses_test_houses_only():
    ecfg = compose([]).eval.evaluate
    assert ecfg.split == "test" and ecfg.n_houses >= 13
    seeds = evaluation_seeds(ecfg)
    assert len(seeds) == ecfg.n_houses and all(split_of(s) == "test" for s in seeds)
    cmd = multirun_command(ecfg, ["recon=fast"], Path("/tmp/x"))
    assert f"scene.seed={','.join(map(str, seeds))}" in cmd and "hydra/launcher=local_parallel" in cmd
    assert cmd[-1] == "recon=fast" and "-m" in cmd
    with pytest.raises(UserError, match="test split"):
        evaluation_seeds(compose(["eval.evaluate.seeds=[0,1]"]).eval.evaluate)


def test_jobs_side_by_side_are_different_houses():
    """Hydra's job order for the evaluation command: the house varies fastest, so two parallel jobs never
    share (and wait on) one house's upstream stages."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    ecfg = compose(["eval.evaluate.seeds=[1000,1001,1002]"]).eval.evaluate
    assert list(ecfg.sweep) == ["memory.seed=0,1"]
    cmd = multirun_command(ecfg, [], Path("/tmp/x"))
    swept = [a for a in cmd if a.startswith(("scene.seed=", "memory.seed="))]
    parsed = OverridesParser.create().parse_overrides(swept)
    jobs = BasicSweeper.split_arguments(parsed, None)[0]
    houses = [next(o for o in j if o.startswith("scene.seed=")) for j in jobs]
    assert len(jobs) == 6
    assert all(a != b for a, b in zip(houses, houses[1:3]))
    assert houses[:3] == ["scene.seed=1000", "scene.seed=1001", "scene.seed=1002"]


def test_eval_house_size_is_drawn_from_the_seed():
    sizes = {}
    sc = compose(["scene=eval_house"]).scene
    for s in default_seeds("test", 13):
        sc.seed = s
        assert sc.name == f"house_{s}"                       # one artifact folder per house
        n, area = house_size(sc)
        assert 5 <= n <= 9 and 0.85 * 28.6 * n - 0.1 <= area <= 1.15 * 28.6 * n + 0.1
        assert house_size(sc) == (n, area)                   # deterministic
        sizes[s] = n
    assert [sizes[s] for s in sorted(sizes)] == [5, 6, 7, 8, 9, 5, 6, 7, 8, 9, 5, 6, 7]   # every size
    demo = compose(["scene=demo"]).scene
    assert house_size(demo) == (7, 200.0)                    # fixed-size scenes are unchanged


def test_eval_house_generates_its_drawn_room_count():
    sc = compose(["scene=eval_house", "scene.seed=3"]).scene       # a dev seed
    n, _ = house_size(sc)
    assert len(generate_house(sc).rooms) == n
