"""The agent: the paper's discrete action space with collisions against a navigability grid.

State: ground position (x, z) in world metres, yaw (deg, about world +y; 0 looks along -z
like Habitat, positive turns left), camera pitch (deg, positive looks up). The camera sits
``height_m`` above the floor. Poses are produced as Habitat RUB quaternions and converted to
OpenCV RDF camera-to-world matrices by :mod:`pipeline.camera`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.camera import habitat_to_c2w, rot_to_quat
from pipeline.world.geometry import Grid

ACTIONS = ("forward", "turn_left", "turn_right", "look_up", "look_down", "stop")


def yaw_pitch_rotation(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """Habitat RUB camera rotation [3, 3]: R_y(yaw) @ R_x(pitch)."""
    y, p = np.deg2rad(yaw_deg), np.deg2rad(pitch_deg)
    ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    return ry @ rx


def heading_vector(yaw_deg: float) -> np.ndarray:
    """Ground-plane forward direction (x, z) of the agent for ``yaw_deg`` (0 -> -z)."""
    y = np.deg2rad(yaw_deg)
    return np.array([-np.sin(y), -np.cos(y)])


@dataclass
class AgentState:
    x: float
    z: float
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0

    def habitat_pose(self, cam_height_m: float, floor_y: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(quaternion xyzw [4], position [3]) of the camera in Habitat RUB convention."""
        q = rot_to_quat(yaw_pitch_rotation(self.yaw_deg, self.pitch_deg))
        return q, np.array([self.x, floor_y + cam_height_m, self.z])

    def c2w(self, cam_height_m: float, floor_y: float = 0.0) -> np.ndarray:
        """OpenCV RDF camera-to-world [4, 4] float64."""
        q, p = self.habitat_pose(cam_height_m, floor_y)
        return habitat_to_c2w(q, p)


class Agent:
    """Discrete-action agent; ``navigable`` [Gz, Gx] bool already accounts for the base radius."""

    def __init__(self, state: AgentState, navigable: np.ndarray, grid: Grid, forward_m: float = 0.25,
                 turn_deg: float = 30.0, look_deg: float = 30.0, max_pitch_deg: float = 60.0):
        self.state = state
        self.navigable = navigable
        self.grid = grid
        self.forward_m, self.turn_deg, self.look_deg, self.max_pitch = forward_m, turn_deg, look_deg, max_pitch_deg

    def free(self, x: float, z: float) -> bool:
        r, c = self.grid.to_cell(x, z)
        return bool(self.grid.inside(r, c) and self.navigable[r, c])

    def step(self, action: str) -> bool:
        """Apply ``action``; returns True when a forward move was stopped by a collision.

        A blocked forward move advances to the last free point along the segment (sampled
        every half cell), so the agent stops at the wall instead of passing through it.
        """
        s = self.state
        if action == "forward":
            h = heading_vector(s.yaw_deg)
            n = max(int(np.ceil(self.forward_m / (self.grid.cell_m / 2))), 1)
            last = (s.x, s.z)
            for i in range(1, n + 1):
                x, z = s.x + h[0] * self.forward_m * i / n, s.z + h[1] * self.forward_m * i / n
                if not self.free(x, z):
                    s.x, s.z = last
                    return True
                last = (x, z)
            s.x, s.z = last
            return False
        if action == "turn_left":
            s.yaw_deg = (s.yaw_deg + self.turn_deg) % 360.0
        elif action == "turn_right":
            s.yaw_deg = (s.yaw_deg - self.turn_deg) % 360.0
        elif action == "look_up":
            s.pitch_deg = min(s.pitch_deg + self.look_deg, self.max_pitch)
        elif action == "look_down":
            s.pitch_deg = max(s.pitch_deg - self.look_deg, -self.max_pitch)
        elif action != "stop":
            raise ValueError(f"unknown action {action!r}; expected one of {ACTIONS}")
        return False
