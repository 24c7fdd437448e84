"""The simulator behind navigation: a small interface and its procedural-world implementation.

Interface (:class:`NavSimulator`), all poses in the Habitat world frame (y up, metres; yaw in
degrees about +y, 0 looks along -z, positive turns left, as :mod:`pipeline.world.agent`):

* ``reset(x, z, yaw_deg)`` puts the agent on the ground at (x, z) with that heading.
* ``pose() -> (x, z, yaw_deg)`` the agent's true pose (GOAT's GPS + compass).
* ``step(action) -> StepResult`` applies ``forward`` (``forward_m``), ``turn_left`` / ``turn_right``
  (``turn_deg``) or ``stop``; a forward move blocked by the world stops at the obstacle and
  reports ``collided``.
* ``observe() -> Observation``: RGB uint8 [H, W, 3], z-depth float32 [H, W] (metres, 0 = invalid),
  the OpenCV RDF camera-to-world [4, 4] of the frame, and ``instance`` [H, W] int32, the
  simulator's instance buffer (like Habitat's semantic sensor). The agent never reads
  ``instance``; it is there so that a test can fill it with garbage and show the trajectories
  do not change.
* ``intrinsics`` (:class:`pipeline.camera.Intrinsics`), ``depth_range`` (m), ``camera_height_m``.
* For the scorer only (never handed to the agent, see :class:`AgentView`): ``grid``,
  ``navigable`` [Gz, Gx] bool (true navigability for the base radius), ``geodesic(sources)``
  -> [Gz, Gx] metres from a cell set, ``visible_cells(points, cells)``.

A Habitat adapter (real GOAT-Core scenes) would implement the same methods over
``habitat_sim.Simulator`` (agent state, ``step``, sensor observations, ``pathfinder``); none ships
here because none could be tested.

:class:`ProceduralSim` implements it over the procedural house with the exploration's sensor
(:class:`pipeline.world.render.Renderer`, the scene's camera) and the exploration's agent
(:class:`pipeline.world.agent.Agent`, collisions against the house's navigable grid).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from pipeline.camera import Intrinsics
from pipeline.world.agent import Agent, AgentState
from pipeline.world.explore import geodesic_distance
from pipeline.world.geometry import Grid
from pipeline.world.render import Renderer, camera_intrinsics


class Observation:
    """One frame of the agent's camera. ``rgb`` may be given as a zero-argument function: it is then computed
    on first access and kept (the simulator's frames colour themselves only when something looks)."""

    __slots__ = ("_rgb", "depth", "c2w", "instance")

    def __init__(self, rgb: np.ndarray | Callable[[], np.ndarray], depth: np.ndarray, c2w: np.ndarray,
                 instance: np.ndarray):
        self._rgb = rgb
        self.depth = depth          # [H, W] float32 metres, 0 = invalid
        self.c2w = c2w              # [4, 4] float64 OpenCV RDF camera-to-world
        self.instance = instance    # [H, W] int32 simulator instance buffer (ground truth; the agent ignores it)

    @property
    def rgb(self) -> np.ndarray:
        """[H, W, 3] uint8."""
        if callable(self._rgb):
            self._rgb = self._rgb()
        return self._rgb


@dataclass
class StepResult:
    collided: bool
    moved_m: float         # ground distance actually travelled by this action


class NavSimulator(Protocol):
    intrinsics: Intrinsics
    depth_range: tuple[float, float]
    camera_height_m: float

    def reset(self, x: float, z: float, yaw_deg: float) -> None: ...
    def pose(self) -> tuple[float, float, float]: ...
    def step(self, action: str) -> StepResult: ...
    def observe(self) -> Observation: ...


class ProceduralSim:
    """:class:`NavSimulator` over a procedural :class:`~pipeline.world.house.House`.

    ``scene`` is the scene config (camera), ``explore_cfg`` the exploration config (forward step,
    turn angle, base radius): the navigation agent is the exploration's agent. ``on_observe``, when
    given, is called with every :class:`Observation` served (tests record what the agent was handed).
    """

    def __init__(self, house, scene, explore_cfg, on_observe: Callable[[Observation], None] | None = None):
        cam = scene.camera
        self.house = house
        self.grid: Grid = house.grid
        self.renderer = Renderer.from_house(house)
        self.intrinsics = camera_intrinsics(cam)
        self.depth_range = (float(cam.depth_min), float(cam.depth_max))
        self.depth_noise_std = float(cam.depth_noise_std)
        self.camera_height_m = float(cam.height_m)
        self.floor_y = float(house.floor_y)
        self.navigable = house.navigable(float(explore_cfg.base_radius_m))   # [Gz, Gx] bool
        self.forward_m, self.turn_deg = float(explore_cfg.forward_m), float(explore_cfg.turn_deg)
        self._agent: Agent | None = None
        self._rng = np.random.default_rng(int(explore_cfg.seed) + 7)
        self.on_observe = on_observe

    # -- agent side ------------------------------------------------------------------------
    def reset(self, x: float, z: float, yaw_deg: float) -> None:
        self._agent = Agent(AgentState(float(x), float(z), float(yaw_deg) % 360.0, 0.0), self.navigable, self.grid,
                            self.forward_m, self.turn_deg)
        self._rng = np.random.default_rng(12345)

    def pose(self) -> tuple[float, float, float]:
        s = self._agent.state
        return float(s.x), float(s.z), float(s.yaw_deg)

    def step(self, action: str) -> StepResult:
        if action not in ("forward", "turn_left", "turn_right", "stop"):
            raise ValueError(f"navigation action {action!r} is not forward / turn_left / turn_right / stop")
        s = self._agent.state
        x0, z0 = s.x, s.z
        collided = self._agent.step(action)
        return StepResult(bool(collided), float(np.hypot(s.x - x0, s.z - z0)))

    def observe(self) -> Observation:
        c2w = self._agent.state.c2w(self.camera_height_m, self.floor_y)
        fr = self.renderer.render_lazy(c2w, self.intrinsics, self.depth_range, self.depth_noise_std, self._rng)
        obs = Observation(lambda: fr.rgb, fr.depth, c2w, fr.instance)
        if self.on_observe is not None:
            self.on_observe(obs)
        return obs

    # -- scorer side (ground truth) ----------------------------------------------------------
    def geodesic(self, sources: np.ndarray) -> np.ndarray:
        """[Gz, Gx] geodesic metres over the navigable cells from the ``sources`` cells (inf = unreachable)."""
        return geodesic_distance(self.navigable, sources & self.navigable, self.grid.cell_m)

    def visible_from(self, cells_rc: np.ndarray, targets: np.ndarray, instance_id: int) -> np.ndarray:
        """[C] bool: from the camera at ground cell ``cells_rc`` [C, 2] (rows, cols), does at least one
        ray to the points ``targets`` [P, 3] hit instance ``instance_id`` first?"""
        if len(cells_rc) == 0:
            return np.zeros(0, bool)
        x, z = self.grid.to_world(cells_rc[:, 0], cells_rc[:, 1])
        o = np.stack([x, np.full(len(x), self.floor_y + self.camera_height_m), z], 1)      # [C, 3]
        O = np.repeat(o, len(targets), axis=0)                                               # [C*P, 3]
        T = np.tile(targets, (len(o), 1))
        d = T - O
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        hit = self.renderer.cast(O, d)
        ok = np.isfinite(hit["t"])
        inst = np.full(len(O), -1, np.int64)
        inst[ok] = self.renderer.tri_instance[hit["prim"][ok]]
        return (inst == instance_id).reshape(len(o), len(targets)).any(axis=1)


class AgentView:
    """What the navigation agent may touch: reset / pose / step / observe and the camera, nothing else
    (no navigable grid, no geodesic distance, no instance tables)."""

    def __init__(self, sim: NavSimulator):
        self._sim = sim
        self.intrinsics = sim.intrinsics
        self.depth_range = sim.depth_range
        self.camera_height_m = sim.camera_height_m
        self.forward_m = float(getattr(sim, "forward_m", 0.25))

    def reset(self, x: float, z: float, yaw_deg: float) -> None:
        self._sim.reset(x, z, yaw_deg)

    def pose(self) -> tuple[float, float, float]:
        return self._sim.pose()

    def step(self, action: str) -> StepResult:
        return self._sim.step(action)

    def observe(self) -> Observation:
        return self._sim.observe()
