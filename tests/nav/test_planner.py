"""FMM planner and the drive loop on hand-made maps: corridor, door, dead end, unreachable goal,
collision marking and stuck recovery."""

import numpy as np
import pytest
from scipy import ndimage

from pipeline.nav.planner import FMMPlanner, StuckMonitor, distance_field, ring_offsets, wrap_deg, yaw_towards
from pipeline.nav.policy import Navigator, _Budget, SubtaskOutcome
from pipeline.nav.sim import AgentView
from pipeline.world.geometry import disk

from tests.nav.helpers import CELL, GridSim, cell_xz, empty_map, nav_cfg

RADIUS_CELLS = 0.17 / CELL


def scene(obstacles: np.ndarray, known: bool = True, margin: float | None = None):
    """(sim, navmap): the sim's free space = not within the base radius of an obstacle or the border;
    the map knows the obstacles when ``known``."""
    blocked = ndimage.binary_dilation(obstacles, structure=disk(RADIUS_CELLS))
    free = ~blocked
    free[:4, :] = free[-4:, :] = free[:, :4] = free[:, -4:] = False
    border = np.zeros_like(obstacles)
    border[0, :] = border[-1, :] = border[:, 0] = border[:, -1] = True
    cfg = nav_cfg(**({} if margin is None else {"map.plan_margin_m": margin}))
    return GridSim(free), empty_map(obstacles.shape, cfg, occupied=(obstacles | border) if known else border)


def navigator(sim, navmap, **over):
    cfg = nav_cfg(**over)
    nav = Navigator(AgentView(sim), navmap, cfg, None, 30.0)
    nav.out = SubtaskOutcome()
    nav.queue = []
    nav.stuck = StuckMonitor(cfg.planner, 30.0)
    return nav


def goal_disc(shape, r, c, radius_cells=2):
    g = np.zeros(shape, bool)
    rr, cc = np.mgrid[: shape[0], : shape[1]]
    g[np.hypot(rr - r, cc - c) <= radius_cells] = True
    return g


def drive(obstacles, start_rc, yaw, goal_rc, known=True, max_steps=200, margin=None):
    sim, m = scene(obstacles, known, margin)
    sim.reset(*cell_xz(*start_rc), yaw)
    nav = navigator(sim, m, max_steps=max_steps)
    try:
        res = nav.drive(goal_disc(obstacles.shape, *goal_rc), "test")
    except _Budget:
        res = "budget"
    return res, nav, sim


def test_ring_offsets_and_angles():
    ring = ring_offsets(4, 5)
    d = np.hypot(ring[:, 0], ring[:, 1])
    assert d.min() >= 4 and d.max() <= 5 and len(ring) > 20
    assert wrap_deg(190) == -170 and wrap_deg(-180) == 180
    # yaw 0 looks along -z, 90 along -x (positive turns left)
    assert yaw_towards(0, 0, 0, -1) == pytest.approx(0)
    assert yaw_towards(0, 0, -1, 0) == pytest.approx(90)


def test_distance_field_straight_and_blocked():
    trav = np.ones((20, 40), bool)
    g = np.zeros_like(trav)
    g[10, 5] = True
    f = distance_field(trav, g, 0.05)
    assert f[10, 35] == pytest.approx(30 * 0.05, rel=0.02)
    trav[:, 20] = False                     # a full wall: the far side is unreachable
    f = distance_field(trav, g, 0.05)
    assert np.isinf(f[10, 35]) and np.isfinite(f[10, 15])


def test_straight_corridor():
    obst = np.zeros((30, 120), bool)
    obst[:10, :] = obst[20:, :] = True      # corridor rows 10..19 (0.5 m wide)
    res, nav, sim = drive(obst, (15, 10), 270.0, (15, 100))   # yaw 270 looks along +x
    x, z, _ = sim.pose()
    assert res == "reached" and abs(x - 100 * CELL) <= 0.25
    # 90 cells = 4.5 m: 18 forward steps, no turns needed, no collisions
    acts = [e[4] for e in nav.out.log]
    assert acts.count("forward") <= 19 and nav.out.collisions == 0


@pytest.mark.parametrize("margin", [0.0, 0.05])
def test_door_between_rooms(margin):
    """Through a 0.6 m door with either clearance; 5 cm beyond the base radius keeps it off the frame
    (no margin, the dev study's choice, may graze it)."""
    obst = np.zeros((80, 80), bool)
    obst[:, 40] = True
    obst[50:62, 40] = False                 # a 0.6 m door
    res, nav, sim = drive(obst, (20, 20), 0.0, (20, 60), margin=margin)
    assert res == "reached"
    cols = [sim.grid.to_cell(e[1], e[2])[1] for e in nav.out.log]
    rows = [sim.grid.to_cell(e[1], e[2])[0] for e in nav.out.log]
    crossing = [r for r, c in zip(rows, cols) if 38 <= c <= 42]
    assert crossing and all(50 <= r <= 61 for r in crossing)  # it went through the door
    assert nav.out.collisions <= (0 if margin > 0 else 2)


def test_dead_end_goes_around():
    # a U-shaped pocket open to the west; the goal lies behind its closed east side
    obst = np.zeros((80, 100), bool)
    obst[25, 30:60] = obst[55, 30:60] = True
    obst[25:56, 60] = True
    res, nav, sim = drive(obst, (40, 50), 90.0, (40, 80), max_steps=400)
    assert res == "reached"
    assert nav.out.path_m > (80 - 50) * CELL * 1.5        # it had to leave the pocket
    assert nav.out.collisions == 0


def test_unreachable_goal():
    obst = np.zeros((60, 60), bool)
    obst[30:50, 30] = obst[30:50, 50] = obst[30, 30:51] = obst[50, 30:51] = True   # a closed box
    res, nav, sim = drive(obst, (10, 10), 0.0, (40, 40))
    assert res == "unreachable" and nav.out.steps == 0


def test_collision_marking_and_replanning_around_an_unknown_wall():
    """The map does not know the wall: the agent bumps into it, marks it, and finds the door."""
    obst = np.zeros((80, 80), bool)
    obst[:, 40] = True
    obst[8:20, 40] = False
    # 5 cm clearance: without it the agent also grazes the door frame, whose mark lies off the wall line
    res, nav, sim = drive(obst, (60, 20), 270.0, (60, 60), known=False, max_steps=300, margin=0.05)
    assert res == "reached"
    assert nav.out.collisions >= 1 and nav.map.collision.any()
    marked = np.argwhere(nav.map.collision)
    assert (np.abs(marked[:, 1] - 40) <= 6).all()          # the marks sit on the wall


@pytest.mark.parametrize("forget", [False, True])
def test_collision_marks_that_seal_the_door_are_forgotten_when_no_path_is_left(forget):
    """Collision marks across the only door (the agent bumped there before) leave no path even on the
    relaxed map: without ``map.forget_collisions`` the drive ends unreachable at once; with it the marks
    are dropped, ``blocked`` is the depth obstacles' dilation again, and the agent drives through."""
    obst = np.zeros((80, 80), bool)
    obst[:, 40] = True
    obst[50:62, 40] = False                 # a 0.6 m door
    sim, m = scene(obst)
    clean = m.blocked.copy()
    m.collision[48:64, 38:43] = True        # stale marks filling the doorway
    m._note(m._stamp(np.argwhere(m.collision)))
    sim.reset(*cell_xz(20, 20), 0.0)
    nav = navigator(sim, m, **{"map.forget_collisions": forget})
    res = nav.drive(goal_disc(obst.shape, 20, 60), "test")
    if forget:
        assert res == "reached" and nav.out.forgot_collisions == 1
        assert not m.collision.any() or nav.out.collisions > 0
        assert m.blocked[clean].all()                                       # at least the depth obstacles' dilation
    else:
        assert res == "unreachable" and nav.out.steps == 0 and nav.out.forgot_collisions == 0


def test_forget_collisions_rebuilds_blocked_from_the_depth_obstacles():
    obst = np.zeros((40, 40), bool)
    obst[:, 20] = True
    _, m = scene(obst)
    clean, clean_relaxed = m.blocked.copy(), m.blocked_relaxed.copy()
    assert not m.forget_collisions()                       # nothing to drop
    m.mark_collision(0.5, 0.5, 0.0)
    assert m.collision.any() and (m.blocked & ~clean).any()
    v = m.version
    assert m.forget_collisions() and m.version > v
    assert not m.collision.any() and (m.blocked == clean).all() and (m.blocked_relaxed == clean_relaxed).all()


def test_stuck_monitor_hands_out_recovery():
    cfg = nav_cfg().planner
    s = StuckMonitor(cfg, 30.0)
    assert s.record("forward", True) == [] and s.record("turn_left", False) == []
    assert s.record("forward", True) == []
    rec = s.record("forward", True)
    assert rec == ["turn_left"] * 3 + ["forward"] and s.n_recoveries == 1
    assert s.record("forward", False) == [] and s.consecutive == 0
    sides = []
    for _ in range(5):
        for _ in range(2):
            s.record("forward", True)
        sides.append(s.record("forward", True)[0])
    assert sides == ["turn_left"] * 2 + ["turn_right"] * 3   # left x 3 (one above), right x 3, ...


def test_stuck_recovery_in_the_drive_loop():
    """A wall the map never learns (no depth, collision marking switched off): without recovery the agent
    pushes into it until the step limit; with recovery it slides along and reaches the goal."""
    obst = np.zeros((60, 60), bool)
    obst[25:36, 35] = True
    out = {}
    for stuck in (3, 10 ** 6):
        sim, m = scene(obst, known=False)
        m.mark_collision = lambda *a: None
        sim.reset(*cell_xz(30, 20), 270.0)
        nav = navigator(sim, m, max_steps=150, **{"planner.stuck_collisions": stuck})
        try:
            out[stuck] = (nav.drive(goal_disc(obst.shape, 30, 50), "test"), nav.out.recoveries)
        except _Budget:
            out[stuck] = ("budget", nav.out.recoveries)
    assert out[3][0] == "reached" and out[3][1] >= 1
    assert out[10 ** 6] == ("budget", 0)


def test_replan_only_when_a_cell_on_the_way_gets_blocked():
    g = np.zeros((40, 40), bool)
    g[20, 35] = True
    from tests.nav.helpers import grid_for
    from omegaconf import OmegaConf
    pc = OmegaConf.to_container(nav_cfg().planner)
    p = FMMPlanner(grid_for(g), OmegaConf.create(pc))
    p.set_goal(g)
    trav = np.ones_like(g)
    x, z = cell_xz(20, 5)
    assert p.act(lambda: trav, x, z, 270.0, np.zeros((0, 2), int)) == "forward"
    assert p.n_fmm == 1
    behind = np.array([[20, 1]])              # farther from the goal than the agent: no replan
    assert not p.needs_replan(x, z, behind)
    aside = np.array([[5, 30]])               # nearer the goal but off the way: the path stays shortest
    assert not p.needs_replan(x, z, aside)
    ahead = np.array([[20, 20]])              # on the way: replan
    assert p.needs_replan(x, z, ahead)
    far = np.array([[20, 32]])                # on the way but beyond the 3 m lookahead (1.35 m here: within)
    assert p.needs_replan(x, z, far)
    p.cfg.replan_lookahead_m = 0.5            # 10 cells ahead: the far cell waits for a later step
    assert not p.needs_replan(x, z, far) and [20, 32] in p._pending.tolist()
    x2, z2 = cell_xz(20, 25)
    assert p.needs_replan(x2, z2, np.zeros((0, 2), int))   # ... and is caught once the agent gets near


# -- the scan decision ----------------------------------------------------------------------------------

class ScriptedVerifier:
    """Verdicts from a script: call i returns scores[i], accepted when >= 0.5, matched pixel (0, i)."""

    def __init__(self, scores):
        self.scores, self.calls = list(scores), 0

    def check(self, rgb, depth, goal, rank=1):
        from pipeline.nav.verify import Verdict

        s = self.scores[self.calls]
        px = np.zeros(depth.shape, bool)
        px[0, self.calls % depth.shape[1]] = True
        self.calls += 1
        return Verdict(s >= 0.5, s, px)


@pytest.mark.parametrize("rule, turns, taken", [("first", 2, 0.6), ("best", 12, 0.9)])
def test_scan_decision_first_stops_best_takes_the_top_frame(rule, turns, taken, monkeypatch):
    """Frames 2 and 5 pass (0.6, then 0.9): ``first`` accepts frame 2 after two turns, ``best`` scans all
    twelve and accepts frame 5; a scan where nothing passes is rejected after twelve turns under both."""
    from pipeline.nav.verify import GoalQuery

    scores = [0.1, 0.6, 0.2, 0.3, 0.9, 0.1, 0.0, 0.2, 0.4, 0.1, 0.3, 0.2]
    sim, m = scene(np.zeros((40, 40), bool))
    sim.reset(*cell_xz(20, 20), 0.0)
    nav = navigator(sim, m, scan_decision=rule)
    nav.verifier = ScriptedVerifier(scores)
    nav.agent.intrinsics = sim.intrinsics
    seen = []
    monkeypatch.setattr(nav, "_accept", lambda v, obs, rank: seen.append(v.score))
    goal = GoalQuery("g", "object", np.zeros(4, np.float32))
    assert nav._scan(goal, 1) is True
    assert seen == [taken] and nav.out.steps == turns and nav.verifier.calls == turns
    nav2 = navigator(sim, m, scan_decision=rule)
    nav2.verifier = ScriptedVerifier([0.1] * 12)
    assert nav2._scan(goal, 3) is False and nav2.out.rejected == [3] and nav2.out.steps == 12


def _turns_and_result(obst, start_rc, yaw, goal_rc, lookahead_m, max_steps=300):
    sim, m = scene(obst)
    sim.reset(*cell_xz(*start_rc), yaw)
    nav = navigator(sim, m, max_steps=max_steps, **{"planner.lookahead_m": lookahead_m})
    res = nav.drive(goal_disc(obst.shape, *goal_rc), "test")
    acts = [e[4] for e in nav.out.log]
    return res, acts, nav


def test_lookahead_follows_a_diagonal_with_fewer_turns():
    """A goal at 45 deg, half-way between two 30-deg headings, across an empty room: both aims reach it,
    the far aim point with fewer turns and no more steps (the ring's 0.25 m aim turns back and forth)."""
    obst = np.zeros((120, 120), bool)
    ring = _turns_and_result(obst, (100, 20), 0.0, (30, 90), 0.0)
    far = _turns_and_result(obst, (100, 20), 0.0, (30, 90), 1.0)
    assert ring[0] == far[0] == "reached"
    n_turns = [sum(a.startswith("turn") for a in r[1]) for r in (ring, far)]
    assert n_turns[1] < n_turns[0]
    assert len(far[1]) <= len(ring[1])
    assert far[2].out.collisions == 0


def test_lookahead_does_not_cut_a_corner():
    """An L-shaped corridor: the aim point is always in straight sight on the planning map, so the agent
    turns the corner without touching the inner wall."""
    obst = np.ones((100, 100), bool)
    obst[70:86, 10:86] = False               # east-west leg (rows 70-85)
    obst[10:86, 70:86] = False               # north-south leg (cols 70-85)
    res, acts, nav = _turns_and_result(obst, (78, 15), 270.0, (15, 78), 1.0)
    assert res == "reached" and nav.out.collisions == 0


def test_segment_clear_sees_walls_and_newly_blocked_cells():
    grid = type("G", (), {"cell_m": CELL})()
    p = FMMPlanner(grid, nav_cfg().planner)
    p.field = np.zeros((20, 20))
    p.field[:, 10] = np.inf                  # a wall at column 10
    p._pending = np.zeros((0, 2), np.int64)
    assert p.segment_clear(5, 2, 15, 8) and not p.segment_clear(5, 2, 5, 15)
    p._pending = np.array([[10, 5]])         # blocked after the field was computed
    assert not p.segment_clear(10, 2, 10, 8) and p.segment_clear(2, 2, 2, 8)
