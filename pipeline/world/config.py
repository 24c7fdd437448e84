"""Config schema of the world (scene generator, camera, goal generation) and of exploration.

All lengths are metres, all angles degrees. YAML defaults live in ``conf/scene/*.yaml`` and
``conf/explore/*.yaml``; the dataclass defaults equal ``conf/scene/demo.yaml`` /
``conf/explore/default.yaml``.
"""

from dataclasses import dataclass, field
from typing import List, Optional


@dataclass
class CameraConfig:
    """Pinhole camera. Default: the GOAT-Core recording camera (640x480, fx = fy = 388.19, 0.88 m high).

    ``width/height/fx/fy/cx/cy`` describe the full-resolution camera; frames are rendered (or, for
    GOAT-Core recordings, resized) at ``resolution_scale`` x that resolution (CPU default 0.25 ->
    160x120). ``hfov_deg > 0`` overrides fx/fy/cx/cy with a centred square-pixel camera of that
    horizontal field of view (the paper's Stretch camera: 42 deg at 1.31 m, see
    ``conf/scene/demo_stretch.yaml``).
    """

    width: int = 640               # image width (pixels) before resolution_scale
    height: int = 480              # image height (pixels) before resolution_scale
    fx: float = 388.19             # focal lengths and principal point (pixels, at width x height)
    fy: float = 388.19             # (see fx)
    cx: float = 319.5              # (see fx)
    cy: float = 239.5              # (see fx)
    hfov_deg: float = 0.0           # > 0: derive fx = fy from this HFOV instead
    height_m: float = 0.88          # camera height above the floor, metres
    resolution_scale: float = 0.25  # CPU default: render at 160x120
    depth_min: float = 0.5          # depth outside [depth_min, depth_max] is stored as 0 (invalid)
    depth_max: float = 5.0         # (see depth_min)
    depth_noise_std: float = 0.0    # relative Gaussian depth noise (sigma = std x depth); 0 = exact


@dataclass
class TextGoalConfig:
    """How the procedural text goals are written (:func:`pipeline.world.goals.describe`).

    The mention probabilities are set so that the shares of descriptions naming a room, a neighbouring
    object, a colour, a material and a size word, and the length in words, match GOAT-Core's real
    descriptions under one counting rule (:mod:`pipeline.world.text_stats`; real: room 6 %, relation
    96 %, colour 44 %, material 40 %, size 10 %, median 18 words; docs/evaluation.md "Text goals";
    tests/world/test_text_stats.py checks the shares on dev houses)."""

    p_colour: float = 0.34          # the target's colour is named
    p_material: float = 0.40        # its material is named
    p_size: float = 0.30            # its size word, when it has one (about a third of the instances do)
    p_room: float = 0.06            # its room, by type ("in the kitchen"), never by index
    p_second: float = 0.9           # a second sentence with a further fact about the neighbourhood
    max_neighbours: int = 3         # a "near" list names 2..this many neighbours (fewer when the house has fewer)
    far_m: float = 3.0              # no neighbour within near_m: the nearest object up to this far ("closest to")
    paraphrase_share: float = 0.25  # text goals written with the held-out attribute synonyms (goals.parquet paraphrase)


@dataclass
class GoalsConfig:
    """Procedural goal generation (GOAT-Core rules)."""

    n_episodes: int = 3            # episodes of the goal set
    subtasks_per_episode: int = 20  # goals per episode, answered in order
    modality_weights: List[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])  # object, text, image
    image_dist_min_m: float = 1.0   # goal-image viewpoint distance from the instance centre (ground plane)
    image_dist_max_m: float = 2.5  # (see image_dist_min_m)
    image_min_pixels_frac: float = 0.02  # the target must cover at least this fraction of the goal image
    image_tries: int = 60           # viewpoint samples per image goal
    near_m: float = 1.5             # "near the X" relation radius (ground plane, between box surfaces)
    seed_offset: int = 1000         # goals use seed + seed_offset (house uses seed)
    text: TextGoalConfig = field(default_factory=TextGoalConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)  # the goal camera


@dataclass
class SceneConfig:
    """A scene: ``kind=procedural`` (generated house) or ``kind=goat_core`` (a recording on disk)."""

    name: str = "demo"              # the scene's folder under the artifact root
    kind: str = "procedural"        # procedural (a generated house) | goat_core (a recording on disk)
    seed: int = 0                   # house seed (splits: pipeline/world/splits.py: train, dev, test)
    # --- procedural house -------------------------------------------------------------------
    n_rooms: int = 7                # rooms of the procedural house
    area_m2: float = 200.0          # target floor area of the footprint
    # Size from the seed (evaluation houses, conf/scene/eval_house.yaml): when n_rooms_max > n_rooms,
    # rooms = n_rooms + seed mod (n_rooms_max - n_rooms + 1) (consecutive seeds cycle through every
    # size) and area = rooms x area_per_room_m2 x uniform(1 - area_jitter, 1 + area_jitter);
    # n_rooms_max = 0 keeps n_rooms / area_m2 (pipeline.world.house.house_size).
    n_rooms_max: int = 0
    area_per_room_m2: float = 28.6  # demo house: 200 m^2 / 7 rooms
    area_jitter: float = 0.15       # relative spread of the area when sized from the seed
    aspect_max: float = 1.6         # footprint long side / short side (sampled in [1, aspect_max])
    min_room_m: float = 2.4         # smallest room side
    wall_height_m: float = 2.6      # wall and door sizes (metres)
    wall_thickness_m: float = 0.1   # (see wall_height_m)
    door_width_m: float = 1.0       # (see wall_height_m)
    door_height_m: float = 2.1      # (see wall_height_m)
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
    queries_dir: str = "${paths.shared}/goat-core/queries"   # GOAT-Core query files
    # GOAT-Core depth .npy files: metres per stored unit. null: float depth is read as metres and
    # integer depth (e.g. uint16 millimetres, as many RGB-D recorders write it) is refused; set it
    # (0.001 for millimetres) to multiply every depth value by it, integer or float
    depth_scale: Optional[float] = None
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
    forward_m: float = 0.25         # the paper's actions: forward step (m), turn and look angles (deg)
    turn_deg: float = 30.0          # (see forward_m)
    look_deg: float = 30.0          # (see forward_m)
    base_radius_m: float = 0.17     # agent base radius (m)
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


# ------------------------------------------------------------------------------------------
# validation (the runner calls these before any stage runs; see stages/explore.py, goals.py)
# ------------------------------------------------------------------------------------------


def _check(checks: list[tuple[bool, str]], where: str) -> None:
    from pipeline.errors import UserError

    for ok, msg in checks:
        if not ok:
            raise UserError(f"{msg} (set it in {where} or on the command line)")


def _finite(node, prefix: str, names: tuple[str, ...], where: str) -> None:
    """One-line UserError for a NaN / inf among the float fields ``names`` (checked before any comparison)."""
    import math

    _check([(math.isfinite(float(node[n])), f"{prefix}.{n}={node[n]} must be a finite number") for n in names], where)


def validate_camera(cam, prefix: str) -> None:
    """One-line UserError for a camera the renderer / reader cannot use (sizes in pixels, depths in metres)."""
    _finite(cam, prefix, ("fx", "fy", "cx", "cy", "hfov_deg", "height_m", "resolution_scale", "depth_min", "depth_max",
                          "depth_noise_std"), "conf/scene/*.yaml")
    scale = float(cam.resolution_scale)
    _check([
        (int(cam.width) >= 1 and int(cam.height) >= 1, f"{prefix}.width/height must be >= 1 pixel, got {cam.width}x{cam.height}"),
        (scale > 0, f"{prefix}.resolution_scale={scale} must be > 0"),
        (round(int(cam.width) * scale) >= 1 and round(int(cam.height) * scale) >= 1,
         f"{prefix}.resolution_scale={scale} gives a {round(int(cam.width) * scale)}x{round(int(cam.height) * scale)} image; "
         "it must be at least 1x1"),
        (float(cam.hfov_deg) > 0 or (float(cam.fx) > 0 and float(cam.fy) > 0),
         f"{prefix}.fx/fy must be > 0 (or set hfov_deg), got {cam.fx}, {cam.fy}"),
        (0 <= float(cam.hfov_deg) < 180, f"{prefix}.hfov_deg={cam.hfov_deg} must be in [0, 180) (0 = use fx/fy)"),
        (0 <= float(cam.depth_min) < float(cam.depth_max),
         f"{prefix}.depth_min/depth_max must satisfy 0 <= depth_min < depth_max, got {cam.depth_min}, {cam.depth_max}"),
        (float(cam.depth_noise_std) >= 0, f"{prefix}.depth_noise_std={cam.depth_noise_std} must be >= 0"),
    ], "conf/scene/*.yaml")


def validate_scene(scene) -> None:
    """One-line UserError for scene values no stage can use (before any stage runs)."""
    import re

    safe = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,127}")  # names folders: no '/', '..' or spaces
    scale = scene.get("depth_scale")
    g = scene.goals
    w = list(g.modality_weights)
    _finite(scene, "scene", ("area_m2",), "conf/scene/*.yaml")
    _check([
        (scene.kind in ("procedural", "goat_core"), f"scene.kind={scene.kind!r} is not known; use 'procedural' or 'goat_core'"),
        (int(scene.seed) >= 0, f"scene.seed={scene.seed} must be >= 0 (house seeds: dev 0-999, test 1000-1999, "
                               f"train 100000-199999)"),
        (not scene.full_id or bool(safe.fullmatch(str(scene.full_id))),
         f"scene.full_id={scene.full_id!r} must be an HM3D id such as 00853-5cdEh9F2hJL (letters, digits, '_', '-')"),
        (bool(safe.fullmatch(str(scene.sequence))),
         f"scene.sequence={scene.sequence!r} must be a folder name (letters, digits, '_', '-')"),
        (scale is None or (float(scale) == float(scale) and 0 < float(scale) < float("inf")),
         f"scene.depth_scale={scale} must be a positive number of metres per depth unit (0.001 for millimetres) "
         f"or null"),
        (int(scene.frame_stride) >= 1, f"scene.frame_stride={scene.frame_stride} must be >= 1"),
        (int(scene.max_frames) >= 0, f"scene.max_frames={scene.max_frames} must be >= 0 (0 = all)"),
        (scene.kind != "procedural" or int(scene.n_rooms) >= 1, f"scene.n_rooms={scene.n_rooms} must be >= 1"),
        (scene.kind != "procedural" or float(scene.area_m2) > 0, f"scene.area_m2={scene.area_m2} must be > 0"),
        # a goal set with nothing in it leaves localize, navigate and both scorers nothing to do
        (scene.kind != "procedural" or (int(g.n_episodes) >= 1 and int(g.subtasks_per_episode) >= 1),
         f"scene.goals.n_episodes={g.n_episodes} and subtasks_per_episode={g.subtasks_per_episode} must both be >= 1 "
         f"(the goal set would be empty: nothing to localize or navigate)"),
        (scene.kind != "procedural" or (len(w) == 3 and all(float(v) >= 0 for v in w) and sum(map(float, w)) > 0),
         f"scene.goals.modality_weights={list(w)}: need three non-negative weights (object, text, image), not all 0"),
    ], "conf/scene/*.yaml")
    validate_camera(scene.camera, "scene.camera")
    validate_camera(scene.goals.camera, "scene.goals.camera")


def validate_explore(ex) -> None:
    """One-line UserError for exploration values the agent cannot use (step counts, lengths, angles)."""
    _check([
        (int(ex.max_steps) >= 1, f"explore.max_steps={ex.max_steps} must be >= 1"),
        (int(ex.seed) >= 0, f"explore.seed={ex.seed} must be >= 0"),
        (float(ex.forward_m) > 0, f"explore.forward_m={ex.forward_m} must be > 0"),
        (float(ex.turn_deg) > 0, f"explore.turn_deg={ex.turn_deg} must be > 0"),
        (float(ex.cell_m) > 0, f"explore.cell_m={ex.cell_m} must be > 0"),
        (float(ex.base_radius_m) > 0, f"explore.base_radius_m={ex.base_radius_m} must be > 0"),
        (float(ex.obstacle_min_m) < float(ex.obstacle_max_m),
         f"explore.obstacle_min_m must be < obstacle_max_m, got {ex.obstacle_min_m}, {ex.obstacle_max_m}"),
        (int(ex.ray_stride) >= 1, f"explore.ray_stride={ex.ray_stride} must be >= 1"),
        (int(ex.replan_every) >= 1, f"explore.replan_every={ex.replan_every} must be >= 1"),
        (int(ex.min_frontier_cells) >= 1, f"explore.min_frontier_cells={ex.min_frontier_cells} must be >= 1"),
    ], "conf/explore/*.yaml")
