"""Agent actions, poses and collisions."""

import numpy as np
from scipy import ndimage

from pipeline.camera import backproject, Intrinsics, c2w_to_habitat
from pipeline.world.agent import Agent, AgentState, heading_vector
from pipeline.world.geometry import Grid, disk
from pipeline.world.house import generate_house

from .conftest import tiny_scene


def _wall_world(wall_x=3.0, radius=0.17):
    grid = Grid(0.0, 0.0, 0.05, (100, 100))          # 5 x 5 m
    occ = np.zeros(grid.shape, bool)
    occ[:, int(round(wall_x / 0.05)):] = True          # everything at x >= wall_x is wall
    nav = ~ndimage.binary_dilation(occ, structure=disk(radius / 0.05))
    return grid, nav


def test_forward_stops_at_wall():
    grid, nav = _wall_world()
    s = AgentState(1.0, 2.5, yaw_deg=-90.0)          # yaw -90 deg faces +x
    np.testing.assert_allclose(heading_vector(-90.0), [1.0, 0.0], atol=1e-12)
    a = Agent(s, nav, grid)
    hit = [a.step("forward") for _ in range(20)]
    assert hit[0] is False and hit[-1] is True
    # wall face at 3.0 m, centre of the first wall cell at 3.0: stops within the radius band
    assert 3.0 - 0.17 - 0.1 <= s.x < 3.0 - 0.17 + 1e-9
    assert abs(s.z - 2.5) < 1e-9
    x_before = s.x
    assert a.step("forward") is True and s.x == x_before   # keeps blocking


def test_forward_moves_exactly_forward_m_when_free():
    grid, nav = _wall_world()
    s = AgentState(1.0, 2.5, yaw_deg=0.0)            # faces -z
    a = Agent(s, nav, grid, forward_m=0.25)
    assert a.step("forward") is False
    np.testing.assert_allclose([s.x, s.z], [1.0, 2.25], atol=1e-12)


def test_turns_and_looks():
    grid, nav = _wall_world()
    s = AgentState(1.0, 1.0, 0.0, 0.0)
    a = Agent(s, nav, grid, turn_deg=30, look_deg=30)
    a.step("turn_left")
    assert s.yaw_deg == 30.0
    a.step("turn_right"), a.step("turn_right")
    assert s.yaw_deg == 330.0
    a.step("look_up"), a.step("look_up"), a.step("look_up")
    assert s.pitch_deg == 60.0                         # clamped
    a.step("look_down")
    assert s.pitch_deg == 30.0


def test_agent_never_enters_walls_in_a_house():
    sc = tiny_scene(seed=3)
    house = generate_house(sc)
    nav = house.navigable(0.17)
    rows, cols = np.nonzero(nav)
    rng = np.random.default_rng(0)
    i = rng.integers(len(rows))
    x, z = house.grid.to_world(rows[i], cols[i])
    s = AgentState(float(x), float(z), 0.0)
    a = Agent(s, nav, house.grid)
    collided = 0
    for _ in range(300):
        act = ["forward", "forward", "forward", "turn_left", "turn_right"][rng.integers(5)]
        collided += a.step(act)
        r, c = house.grid.to_cell(s.x, s.z)
        assert nav[r, c]
    assert collided > 0


def test_pose_convention_centre_pixel_backprojects_forward():
    # Habitat: yaw 0 looks along -z; the camera is 0.88 m above the floor
    intr = Intrinsics(5, 5, 4.0, 4.0, 2.0, 2.0)
    for yaw in (0.0, 90.0, 210.0):
        s = AgentState(1.0, 2.0, yaw, 0.0)
        c2w = s.c2w(0.88)
        depth = np.full((5, 5), 3.0)
        p = backproject(depth, intr, c2w)[2, 2]
        h = heading_vector(yaw)
        np.testing.assert_allclose(p, [1.0 + 3 * h[0], 0.88, 2.0 + 3 * h[1]], atol=1e-9)
        q, pos = c2w_to_habitat(c2w)
        np.testing.assert_allclose(pos, [1.0, 0.88, 2.0])
    # looking up by 30 deg: the centre ray rises
    c2w = AgentState(0.0, 0.0, 0.0, 30.0).c2w(1.0)
    p = backproject(np.full((5, 5), 2.0), intr, c2w)[2, 2]
    np.testing.assert_allclose(p, [0.0, 1.0 + 2 * np.sin(np.pi / 6), -2 * np.cos(np.pi / 6)], atol=1e-9)
