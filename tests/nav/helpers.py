"""Hand-made worlds for the navigation tests: a grid simulator without a renderer."""

from __future__ import annotations

import numpy as np
from omegaconf import OmegaConf

from pipeline.camera import Intrinsics
from pipeline.nav.config import NavConfig
from pipeline.nav.maps import NavMap, mapper_for
from pipeline.nav.sim import Observation, StepResult
from pipeline.world.agent import Agent, AgentState
from pipeline.world.config import ExploreConfig
from pipeline.world.geometry import Grid

CELL = 0.05


def nav_cfg(**over):
    c = OmegaConf.structured(NavConfig)
    for k, v in over.items():
        OmegaConf.update(c, k, v)
    return c


def explore_cfg():
    return OmegaConf.structured(ExploreConfig)


def grid_for(free: np.ndarray) -> Grid:
    return Grid(0.0, 0.0, CELL, free.shape)


class GridSim:
    """A :class:`~pipeline.nav.sim.NavSimulator` on a hand-made free-space grid [Gz, Gx] (True = free floor
    for the agent's centre); observations carry no valid depth, so the map learns only from collisions."""

    def __init__(self, free: np.ndarray):
        self.grid = grid_for(free)
        self.navigable = free
        self.intrinsics = Intrinsics(8, 6, 4.0, 4.0, 3.5, 2.5)
        self.depth_range = (0.5, 5.0)
        self.camera_height_m = 0.88
        self.agent = None

    def reset(self, x, z, yaw):
        self.agent = Agent(AgentState(x, z, yaw % 360.0), self.navigable, self.grid, 0.25, 30.0)

    def pose(self):
        s = self.agent.state
        return s.x, s.z, s.yaw_deg

    def step(self, action):
        s = self.agent.state
        x0, z0 = s.x, s.z
        col = self.agent.step(action)
        return StepResult(bool(col), float(np.hypot(s.x - x0, s.z - z0)))

    def observe(self):
        s = self.agent.state
        return Observation(np.zeros((6, 8, 3), np.uint8), np.zeros((6, 8), np.float32),
                           s.c2w(self.camera_height_m), np.full((6, 8), -1, np.int32))


def empty_map(shape, cfg=None, occupied: np.ndarray | None = None) -> NavMap:
    """A NavMap on a fresh grid of ``shape``; ``occupied`` cells known as obstacles from the start."""
    g = Grid(0.0, 0.0, CELL, shape)
    m = mapper_for(g, explore_cfg(), 0.0, Intrinsics(8, 6, 4.0, 4.0, 3.5, 2.5))
    if occupied is not None:
        m.occupied |= occupied
    m.explored[:] = True
    return NavMap(g, m, 0.17, (cfg or nav_cfg()).map)


def world(shape) -> np.ndarray:
    """All-free floor with a one-cell wall frame."""
    f = np.ones(shape, bool)
    f[0, :] = f[-1, :] = f[:, 0] = f[:, -1] = False
    return f


def cell_xz(r: int, c: int) -> tuple[float, float]:
    return c * CELL, r * CELL
