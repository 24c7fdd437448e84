"""Config schema of the world (scene generator, camera, goal generation) and of exploration.

All lengths are metres, all angles degrees. YAML defaults live in ``conf/scene/*.yaml`` and
``conf/explore/*.yaml``; the dataclass defaults equal ``conf/scene/demo.yaml`` /
``conf/explore/default.yaml``.
"""

from dataclasses import dataclass, field
from typing import List


@dataclass
class CameraConfig:
    """Pinhole camera. Default: the GOAT-Core recording camera (640x480, fx = fy = 388.19, 0.88 m high).

    ``width/height/fx/fy/cx/cy`` describe the full-resolution camera; frames are rendered (or, for
    GOAT-Core recordings, resized) at ``resolution_scale`` x that resolution (CPU default 0.25 ->
    160x120). ``hfov_deg > 0`` overrides fx/fy/cx/cy with a centred square-pixel camera of that
    horizontal field of view (the paper's Stretch camera: 42 deg at 1.31 m, see
    ``conf/scene/demo_stretch.yaml``).
    """

    width: int = 640
    height: int = 480
    fx: float = 388.19
    fy: float = 388.19
    cx: float = 319.5
    cy: float = 239.5
    hfov_deg: float = 0.0           # > 0: derive fx = fy from this HFOV instead
    height_m: float = 0.88          # camera height above the floor, metres
    resolution_scale: float = 0.25  # CPU default: render at 160x120
    depth_min: float = 0.5          # depth outside [depth_min, depth_max] is stored as 0 (invalid)
    depth_max: float = 5.0
    depth_noise_std: float = 0.0    # relative Gaussian depth noise (sigma = std x depth); 0 = exact


@dataclass
class GoalsConfig:
    """Procedural goal generation (GOAT-Core rules)."""

    n_episodes: int = 3
    subtasks_per_episode: int = 20
    modality_weights: List[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])  # object, text, image
    image_dist_min_m: float = 1.0   # goal-image viewpoint distance from the instance centre (ground plane)
    image_dist_max_m: float = 2.5
    image_min_pixels_frac: float = 0.02  # the target must cover at least this fraction of the goal image
    image_tries: int = 60           # viewpoint samples per image goal
    near_m: float = 1.5             # "near the X" relation radius (ground plane, between box surfaces)
    seed_offset: int = 1000         # goals use seed + seed_offset (house uses seed)
    camera: CameraConfig = field(default_factory=CameraConfig)  # the goal camera


@dataclass
class SceneConfig:
    """A scene: ``kind=procedural`` (generated house) or ``kind=goat_core`` (a recording on disk)."""

    name: str = "demo"
    kind: str = "procedural"
    seed: int = 0
    # --- procedural house -------------------------------------------------------------------
    n_rooms: int = 7
    area_m2: float = 200.0          # target floor area of the footprint
    # Size from the seed (evaluation houses, conf/scene/eval_house.yaml): when n_rooms_max > n_rooms,
    # rooms = n_rooms + seed mod (n_rooms_max - n_rooms + 1) (consecutive seeds cycle through every
    # size) and area = rooms x area_per_room_m2 x uniform(1 - area_jitter, 1 + area_jitter);
    # n_rooms_max = 0 keeps n_rooms / area_m2 (pipeline.world.house.house_size).
    n_rooms_max: int = 0
    area_per_room_m2: float = 28.6  # demo house: 200 m^2 / 7 rooms
    area_jitter: float = 0.15
    aspect_max: float = 1.6         # footprint long side / short side (sampled in [1, aspect_max])
    min_room_m: float = 2.4         # smallest room side
    wall_height_m: float = 2.6
    wall_thickness_m: float = 0.1
    door_width_m: float = 1.0
    door_height_m: float = 2.1
    extra_door_prob: float = 0.35   # chance of a door on an adjacency beyond the spanning tree
    furniture_density: float = 1.0  # multiplies the per-room furniture counts
    small_objects_max: int = 3      # small objects per supporting surface (0..max)
    wall_objects_per_room: int = 2  # pictures, mirrors, clocks, ... per room (plus windows)
    windows_per_room: int = 1       # on exterior walls
    camera: CameraConfig = field(default_factory=CameraConfig)
    goals: GoalsConfig = field(default_factory=GoalsConfig)
    # --- GOAT-Core --------------------------------------------------------------------------
    full_id: str = ""               # e.g. 00853-5cdEh9F2hJL
    sequence: str = "0"             # recording sequence folder under the scene
    queries_dir: str = "${paths.shared}/goat-core/queries"
    frame_stride: int = 1           # GOAT-Core recordings: keep every n-th frame
    max_frames: int = 0             # GOAT-Core recordings: keep at most this many (0 = all)
    # local_pos.txt quaternion order: auto | wxyz (Habitat globalpose, the real files) | xyzw.
    # auto: the order under which every camera is upright (see docs/world.md, GOAT-Core I/O).
    pose_order: str = "auto"
    # "upright": camera up axis within this angle of world +y. Not a tuned value: the two orders give
    # exactly opposite up vectors' y for every line, so any value below 90 separates them; 45 admits
    # the paper's +-30 deg look actions (GOAT-Core README: these recordings have no roll or pitch).
    upright_tol_deg: float = 45.0


@dataclass
class ExploreConfig:
    """Frontier exploration with the paper's action space."""

    max_steps: int = 1500           # step budget (every step records one frame)
    forward_m: float = 0.25
    turn_deg: float = 30.0
    look_deg: float = 30.0
    base_radius_m: float = 0.17
    cell_m: float = 0.05            # occupancy / navigation grid cell (procedural houses: must be 0.05)
    obstacle_min_m: float = 0.1     # obstacle height band above the floor for the occupancy grid
    obstacle_max_m: float = 1.5
    floor_tol_m: float = 0.06       # |y - floor| below this counts as observed floor
    ray_stride: int = 2             # use every n-th pixel (both axes) for mapping
    min_frontier_cells: int = 8     # smaller frontier clusters are ignored
    goal_reached_m: float = 0.4     # a frontier goal counts as reached within this distance
    replan_every: int = 4           # recompute the FMM distance field every n steps
    fallback_radius_frac: float = 0.0  # re-plan with this x base radius when no frontier is reachable (0 = off)
    initial_spin: bool = True       # start with a 360 deg turn
    spin_at_goal: bool = False      # turn 360 deg at every reached frontier
    odometry_drift_m: float = 0.0   # std of the per-step position drift of the recorded poses
    odometry_drift_deg: float = 0.0 # std of the per-step yaw drift of the recorded poses
    seed: int = 0                   # drift / tie-breaking noise
