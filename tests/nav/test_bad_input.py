"""Bad input: an unknown nav.method (one line, exit 2), a goal that cannot be reached and an empty
memory (recorded outcomes, no exception), a localize without the method's predictions (one line)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.errors import UserError
from pipeline.nav.config import validate_nav
from pipeline.nav.episodes import run_method
from pipeline.nav.run import candidate_table
from pipeline.runner import compose

from tests.nav.helpers import GridSim, cell_xz, empty_map, nav_cfg, world

ROOT = Path(__file__).resolve().parents[2]


def test_unknown_method_one_line_exit_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pipeline", "stage=score_nav", "scene=tiny", "nav.method=teleport",
                        f"paths.artifacts={tmp_path}"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "nav.method='teleport' is unknown" in err[0] and "Traceback" not in r.stderr
    assert not any(tmp_path.glob("tiny/*/*"))           # nothing computed


def test_validate_nav_rejects_bad_values():
    cfg = compose(["nav.verify.image_mode=sift"])
    with pytest.raises(UserError, match="image_mode"):
        validate_nav(cfg.nav)
    cfg = compose(["nav.methods.lagmemo.candidates=psychic"])
    with pytest.raises(UserError, match="candidates"):
        validate_nav(cfg.nav)
    cfg = compose(["nav.scan_decision=vote"])
    with pytest.raises(UserError, match="scan_decision"):
        validate_nav(cfg.nav)
    cfg = compose(["nav.verify.frame_rank_step.image=-0.01"])
    with pytest.raises(UserError, match="frame_rank_step"):
        validate_nav(cfg.nav)


def _queries(n=2):
    return pd.DataFrame({"goal_id": [f"g{i}" for i in range(n)], "episode": 0, "subtask": range(n),
                         "modality": "object", "query": "chair", "image_index": -1, "scorable": True})


def test_unreachable_goal_and_empty_memory_are_recorded():
    free = world((60, 60))
    sim = GridSim(free)
    box = np.zeros((60, 60), bool)
    box[35:55, 35] = box[35:55, 55] = box[35, 35:56] = box[55, 35:56] = True    # a closed room in the map
    base = empty_map((60, 60), occupied=box)
    cands = {"g0": np.array([[45 * 0.05, 0.5, 45 * 0.05]])}                         # inside it; g1: no candidate
    res = run_method("lagmemo_noverify", False, _queries(), cands, {}, None, sim, base, {0: (*cell_xz(10, 10), 0.0)},
                     nav_cfg(max_steps=30), None, 30.0, 8)
    s = res.subtasks.set_index("goal_id")
    assert s.loc["g0", "unreachable"] == [1] and s.loc["g0", "outcome"] == "no_candidates"
    assert s.loc["g1", "n_candidates"] == 0 and s.loc["g1", "outcome"] == "no_candidates"
    assert (s["steps"] == 0).all() and s["stopped"].all()          # nothing left to try: the agent issues STOP


def test_localize_without_the_methods_predictions():
    pred = pd.DataFrame({"method": ["vlmaps"], "goal_id": ["g0"], "rank": [1], "x": [0.0], "y": [0.5], "z": [2.0],
                         "score": [0.25]})
    with pytest.raises(UserError, match="localize has no lagmemo predictions"):
        candidate_table(pred, "lagmemo", ["vlmaps"], 5)
    assert candidate_table(pred, "vlmaps", ["vlmaps"], 5)["g0"].tolist() == [[0.0, 0.5, 2.0, 0.25]]   # x, y, z, score
