"""Navigation playback in the viewer on a hand-made navigate table (no artifacts, no browser)."""

import contextlib
import time
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from pipeline.errors import UserError
from pipeline.viewer.app import Viewer
from pipeline.viewer.config import ViewConfig, validate_view
from pipeline.viewer.nav import NavData, nav_command, outcome_line, playback


def hand_nav(scored: bool = True) -> NavData:
    """One method, one episode, two subtasks. Subtask 0 starts at (0, 0) with yaw 0, turns, moves +x to
    (0.5, 0), scans there (one turn), moves to (0.75, 0) and stops; subtask 1 is one move to (1, 0)."""
    sub = pd.DataFrame([
        {"method": "lagmemo", "goal_id": "e0_s00", "episode": 0, "subtask": 0, "modality": "object", "steps": 5,
         "path_m": 0.75, "start_x": 0.0, "start_z": 0.0, "start_yaw": 0.0, "stop_x": 0.75, "stop_z": 0.0,
         "stop_yaw": 270.0, "outcome": "verified", "candidates": [[0.5, 0.4, 1.0], [2.0, 0.4, 2.0]],
         "scan_points": [[0.5, 0.0], [3.0, 3.0]], "accepted_rank": 1, "accepted_xz": [0.6, 0.9]},
        {"method": "lagmemo", "goal_id": "e0_s01", "episode": 0, "subtask": 1, "modality": "text", "steps": 1,
         "path_m": 0.25, "start_x": 0.75, "start_z": 0.0, "start_yaw": 270.0, "stop_x": 1.0, "stop_z": 0.0,
         "stop_yaw": 270.0, "outcome": "budget", "candidates": [], "scan_points": [], "accepted_rank": -1,
         "accepted_xz": []},
    ])
    steps = pd.DataFrame(
        [("lagmemo", "e0_s00", 1, 0.0, 0.0, 270.0, "turn_right", False, "approach"),
         ("lagmemo", "e0_s00", 2, 0.25, 0.0, 270.0, "move_forward", False, "approach"),
         ("lagmemo", "e0_s00", 3, 0.5, 0.0, 270.0, "move_forward", False, "approach"),
         ("lagmemo", "e0_s00", 4, 0.5, 0.0, 300.0, "turn_left", False, "scan"),
         ("lagmemo", "e0_s00", 5, 0.75, 0.0, 270.0, "move_forward", False, "stop"),
         ("lagmemo", "e0_s01", 1, 1.0, 0.0, 270.0, "move_forward", False, "approach")],
        columns=["method", "goal_id", "step", "x", "z", "yaw", "action", "collided", "phase"]).iloc[::-1]  # unsorted
    per = pd.DataFrame([{"method": "lagmemo", "goal_id": "e0_s00", "success": True, "d_stop": 0.3, "spl": 0.8,
                         "failure": ""},
                        {"method": "lagmemo", "goal_id": "e0_s01", "success": False, "d_stop": 2.5, "spl": 0.0,
                         "failure": "exploration"}]) if scored else None
    return NavData(sub, steps, per, ["lagmemo"], 1.0)


def test_playback_poses_trail_and_scans():
    pb = playback(hand_nav(), "lagmemo", 0, 0)
    assert pb.n_poses == 6                                            # start + 5 logged actions
    assert pb.pose(0) == (0.0, 0.0, 0.0)                              # step 0 = the subtask's start pose
    assert pb.pose(2) == (0.25, 0.0, 270.0)                           # steps sorted by their step number
    assert pb.pose(99) == (0.75, 0.0, 270.0) and pb.pose(-3) == pb.pose(0)   # clamped
    np.testing.assert_array_equal(pb.trail(3), [[0, 0], [0, 0], [0.25, 0], [0.5, 0]])
    assert len(pb.scans_done(2)) == 0 and pb.scans_done(3).tolist() == [[0.5, 0.0]]   # (3, 3) is never reached
    assert pb.candidates.shape == (2, 3) and pb.stop == (0.75, 0.0, 270.0)
    assert pb.actions[3] == "turn_left" and pb.phases[3] == "scan"
    empty = playback(hand_nav(), "lagmemo", 0, 1)
    assert empty.candidates.shape == (0, 3) and empty.scan_points.shape == (0, 2) and empty.n_poses == 2
    with pytest.raises(UserError, match="no subtask 7"):
        playback(hand_nav(), "lagmemo", 0, 7)


def test_outcome_line_uses_score_nav_when_present():
    n = hand_nav()
    assert "verified (candidate 1)" in outcome_line(n, playback(n, "lagmemo", 0, 0))
    assert "SUCCESS" in outcome_line(n, playback(n, "lagmemo", 0, 0))
    miss = outcome_line(n, playback(n, "lagmemo", 0, 1))
    assert "budget" in miss and "MISS (2.50 m" in miss and "exploration" in miss
    n2 = hand_nav(scored=False)
    assert outcome_line(n2, playback(n2, "lagmemo", 0, 0)).endswith("not scored (score_nav missing)")


class _Handle:
    def __init__(self, scene, name, kw):
        self.scene, self.name, self.kw = scene, name, kw

    def remove(self):
        self.scene.nodes.pop(self.name, None)


class _Scene:
    """Records the nodes the viewer adds (name -> keyword arguments), as viser's scene would hold them."""

    def __init__(self):
        self.nodes = {}

    def __getattr__(self, attr):
        if not attr.startswith("add_"):
            raise AttributeError(attr)

        def add(name, *args, **kw):
            self.nodes[name] = kw
            return _Handle(self, name, kw)
        return add


def fake_viewer(nav: NavData | None, missing: str = "") -> Viewer:
    goals = pd.DataFrame({"goal_id": ["e0_s00", "e0_s01"], "positions": [[[0.6, 0.5, 0.9]], [[4.0, 0.5, 4.0], [5.0, 0.5, 5.0]]]})
    data = SimpleNamespace(goals=goals, floor_y=0.0)
    v = Viewer(SimpleNamespace(view=ViewConfig()), data, engine=None, nav=nav, nav_missing=missing)
    v.server = SimpleNamespace(scene=_Scene(), atomic=contextlib.nullcontext)
    return v


def test_viewer_draws_the_trajectory_markers_and_moves_the_agent():
    v = fake_viewer(hand_nav())
    v.select_subtask("lagmemo", 0, 0)
    nodes = v.server.scene.nodes
    assert {"/nav/candidate/1", "/nav/candidate/2", "/nav/candidate/1_label", "/nav/scan/0", "/nav/scan/1",
            "/nav/stop", "/nav/target/0", "/nav/path", "/nav/agent", "/nav/trail", "/nav/heading"} <= set(nodes)
    assert nodes["/nav/candidate/1"]["position"] == (0.5, 0.4, 1.0)
    assert nodes["/nav/stop"]["position"][0] == 0.75 and nodes["/nav/stop"]["position"][2] == 0.0
    assert nodes["/nav/target/0"]["position"] == (0.6, 0.5, 0.9)
    a0 = nodes["/nav/agent"]["position"]
    assert (a0[0], a0[2]) == (0.0, 0.0) and v.state.nav["step"] == 0
    v.show_step(3)
    a3 = nodes["/nav/agent"]["position"]
    assert (a3[0], a3[2]) == (0.5, 0.0) and v.state.nav["agent"] == (0.5, 0.0, 270.0)
    assert v.state.nav["phase"] == "approach" and v.state.nav["scans_done"] == 1
    assert len(nodes["/nav/trail"]["points"]) == 3                    # 4 poses -> 3 segments
    # the next subtask replaces the markers: no candidates, two targets
    v.select_subtask("lagmemo", 0, 1)
    assert not any(k.startswith(("/nav/candidate", "/nav/scan")) for k in nodes)
    assert {"/nav/target/0", "/nav/target/1"} <= set(nodes) and v.state.nav["goal_id"] == "e0_s01"


def test_play_steps_to_the_end():
    v = fake_viewer(hand_nav())
    v.select_subtask("lagmemo", 0, 0)
    v.play(fps=500)
    for _ in range(200):
        if v.state.nav["step"] == 5:
            break
        time.sleep(0.01)
    assert v.state.nav["step"] == 5 and v.state.nav["agent"] == (0.75, 0.0, 270.0)


def test_no_navigation_names_the_command():
    cfg = SimpleNamespace(scene=SimpleNamespace(name="tiny"))
    cmd = nav_command(cfg, ["scene=tiny", "view.port=0", "nav=fast"])
    assert cmd == "make navigate SCENE=tiny ARGS=nav=fast"
    v = fake_viewer(None, f"no navigate artifact; make it with `{cmd}`")
    with pytest.raises(UserError, match="make navigate SCENE=tiny"):
        v.select_subtask("lagmemo", 0, 0)
    with pytest.raises(UserError, match="nav_fps"):
        from omegaconf import OmegaConf
        validate_view(OmegaConf.structured(ViewConfig(nav_fps=0)))


def test_outcome_line_names_the_footprint_rule_and_a_forced_stop():
    n = hand_nav()
    n.per_subtask = n.per_subtask.assign(d_stop_footprint=[0.7, 1.6], stopped=[True, False])
    ok = outcome_line(n, playback(n, "lagmemo", 0, 0))
    assert "SUCCESS (STOP 0.70 m from the target's footprint <= 1 m" in ok
    miss = outcome_line(n, playback(n, "lagmemo", 0, 1))
    assert "MISS (1.60 m from the target's footprint, no STOP: step limit, exploration)" in miss
