"""Frontier exploration: mapping primitives and full coverage of a two-room house."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.camera import Intrinsics, look_at
from pipeline.world.config import ExploreConfig
from pipeline.world.explore import OccupancyMapper, explore_house, frontier_cells, geodesic_distance
from pipeline.world.geometry import Grid
from pipeline.world.house import generate_house

from .conftest import tiny_scene


def test_geodesic_distance_goes_around_a_wall():
    trav = np.ones((40, 40), bool)
    trav[5:40, 20] = False                    # wall with a gap at the top rows 0..4
    src = np.zeros_like(trav)
    src[30, 10] = True
    d = geodesic_distance(trav, src, 0.1)
    assert np.isinf(d[~trav]).all()
    # straight-line distance to (30, 30) is 2 m; the shortest path bends around the wall end at
    # (row 4.5, col 20): 2 x hypot(2.55 m, 1.0 m)
    expect = 2 * np.hypot(2.55, 1.0)
    assert abs(d[30, 30] - expect) < 0.05 * expect
    np.testing.assert_allclose(d[30, 15], 0.5, atol=0.06)


def test_frontier_cells_hand_case():
    explored = np.zeros((5, 5), bool)
    explored[:, :3] = True
    occ = np.zeros_like(explored)
    occ[0, 2] = True
    f = frontier_cells(explored, occ)
    assert f[:, 2].tolist() == [False, True, True, True, True]
    assert not f[:, :2].any() and not f[:, 3:].any()


def test_mapper_marks_floor_free_and_wall_occupied():
    grid = Grid(0.0, 0.0, 0.05, (80, 80))
    intr = Intrinsics(21, 15, 10.0, 10.0, 10.0, 7.0)  # a pixel column exactly on the axis
    cfg = ExploreConfig(ray_stride=1)
    m = OccupancyMapper(grid, cfg, floor_y=0.0, intr=intr)
    # camera at (1, 0.9, 3.5) looking along -z at a wall at z = 1.0: every pixel ray ends on the wall
    eye = np.array([1.0, 0.9, 3.5])
    c2w = look_at(eye, eye + np.array([0.0, 0.0, -1.0]))
    from pipeline.camera import pixel_rays
    rays = pixel_rays(intr) @ c2w[:3, :3].T
    depth = (1.0 - eye[2]) / rays[..., 2]                    # z-depth to the plane z = 1
    m.update(depth, c2w)
    r, c = grid.to_cell(1.0, 1.0)
    assert m.occupied[r, c]
    r2, c2 = grid.to_cell(1.0, 2.5)                            # under the rays between camera and wall
    assert m.explored[r2, c2] and not m.occupied[r2, c2]
    assert not m.explored[grid.to_cell(1.0, 0.5)]              # behind the wall: unknown


def test_two_room_house_full_coverage():
    sc = tiny_scene()
    house = generate_house(sc)
    res = explore_house(house, sc, ExploreConfig(), progress=False)
    assert res.coverage >= 0.97, res.coverage
    assert res.stop_reason == "no frontier left"
    assert res.rgb.shape == (len(res.actions), 60, 80, 3) and res.depth.dtype == np.float16
    # the agent never stood on a non-navigable cell
    r, c = house.grid.to_cell(res.path_xz[:, 0], res.path_xz[:, 1])
    assert res.navigable[r, c].all()
    # every instance id in the buffers is an instance of the house
    ids = {i.instance_id for i in house.instances}
    assert set(np.unique(res.instance)) <= ids | {-1}
    # depth agrees with the recorded poses: a second render of frame 5 matches
    from pipeline.world.render import Renderer, camera_intrinsics
    fr = Renderer.from_house(house).render(res.c2w[5], camera_intrinsics(sc.camera), (0.5, 5.0))
    np.testing.assert_allclose(fr.depth.astype(np.float16), res.depth[5])


def test_exploration_is_deterministic_and_respects_budget():
    sc = tiny_scene()
    house = generate_house(sc)
    a = explore_house(house, sc, ExploreConfig(max_steps=20), progress=False)
    b = explore_house(house, sc, ExploreConfig(max_steps=20), progress=False)
    assert len(a.actions) == 21 and a.stop_reason == "budget"
    assert a.actions == b.actions
    np.testing.assert_array_equal(a.c2w, b.c2w)
    np.testing.assert_array_equal(a.rgb, b.rgb)


def test_odometry_drift_changes_recorded_not_rendered_poses():
    sc = tiny_scene()
    house = generate_house(sc)
    a = explore_house(house, sc, ExploreConfig(max_steps=15, odometry_drift_m=0.01, odometry_drift_deg=0.5),
                      progress=False)
    assert np.abs(a.c2w[1:] - a.c2w_true[1:]).max() > 1e-4
    np.testing.assert_allclose(a.c2w[0], a.c2w_true[0])
    R = a.c2w[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)


def test_explore_cell_size_must_match_the_house_grid():
    import pytest

    from pipeline.errors import UserError

    sc = tiny_scene()
    with pytest.raises(UserError, match="explore.cell_m"):
        explore_house(generate_house(sc), sc, ExploreConfig(cell_m=0.1), progress=False)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 40), cell=st.sampled_from([0.05, 0.1, 0.25]))
def test_compiled_ray_carve_marks_the_cells_of_the_array_version(seed, n, cell):
    """The occupancy mapper's compiled carve and its NumPy reference mark the same cells, ray ends outside
    the grid and off-centre origins included."""
    from pipeline.world.explore import _carve, carve_reference
    from pipeline.world.geometry import Grid

    rng = np.random.default_rng(seed)
    ox, oz = rng.uniform(-1, 3, 2)                                          # the camera lies on the grid
    grid = Grid(origin_x=float(ox - rng.uniform(0, 22 * cell)), origin_z=float(oz - rng.uniform(0, 36 * cell)),
                cell_m=cell, shape=(37, 23))
    qx, qz = rng.uniform(-5, 6, (2, int(rng.integers(1, 200))))
    s = np.linspace(0.0, 1.0, n)
    a, b = np.zeros(grid.shape, bool), np.zeros(grid.shape, bool)
    _carve(a, grid.origin_x, grid.origin_z, grid.cell_m, float(ox), float(oz), qx, qz, s)
    carve_reference(b, grid, float(ox), float(oz), qx, qz, s)
    np.testing.assert_array_equal(a, b)
    assert b.any()
