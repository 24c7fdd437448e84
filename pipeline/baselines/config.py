"""Config schema of the VLMaps baseline.

Defaults follow VLMaps' public builder where it states a number (distance
weighting sigma^2 = 0.6 m^2, mask closing 3 iterations, Gaussian smoothing
sigma 0.8 cells); values marked "ours" fill gaps the public code leaves open
(heat-map thresholding on cosine scores, component ranking).
"""

from dataclasses import dataclass, field
from typing import List

#: the heat-map query's modes (``localize.vlmaps.mode``; :mod:`pipeline.baselines.vlmaps.query`)
QUERY_MODES = ("threshold", "labels", "contrast")

# VLMaps' default indoor label set (the 40 Matterport3D categories, its `mp3dcat` list, "void" dropped).
MP3D_VOCABULARY = [
    "wall", "floor", "chair", "door", "table", "picture", "cabinet", "cushion", "window", "sofa", "bed", "curtain",
    "chest of drawers", "plant", "sink", "stairs", "ceiling", "toilet", "stool", "towel", "mirror", "tv monitor",
    "shower", "column", "bathtub", "counter", "fireplace", "lighting", "beam", "railing", "shelving", "blinds",
    "gym equipment", "seating", "board panel", "furniture", "appliances", "clothes", "objects", "misc",
]


@dataclass
class VLMapsQueryConfig:
    """Heat-map query (see :mod:`pipeline.baselines.vlmaps.query`): ``localize.vlmaps`` (querying only;
    not part of the vlmaps grid's key, so a query sweep reuses the grid).

    ``mode``: ``threshold`` (ours: cosine heat map, margin below the peak, components);
    ``labels`` (VLMaps' original: the goal scored against a label set = the goal + ``vocabulary``,
    every cell labelled by its argmax, connected regions of goal cells); ``contrast`` (each cell's goal
    cosine minus its best cosine over the vocabulary, smoothed, then peaks ``peak_spacing_m`` apart).
    """

    mode: str = "labels"              # dev-house study conf/tune/vlmaps.yaml (docs/evaluation.md)
    vocabulary: List[str] = field(default_factory=lambda: list(MP3D_VOCABULARY))
    same_label_cos: float = 0.95      # a vocabulary word this close to the goal embedding *is* the goal: dropped
    peak_spacing_m: float = 1.0       # contrast: minimum ground-plane distance between returned peaks
    smooth_sigma_cells: float = 0.8   # Gaussian smoothing of the cosine heat map (VLMaps: 0.8)
    threshold_margin: float = 0.05    # ours: keep cells within this cosine of the map's peak
    threshold_floor: float = 0.0      # ours: never keep cells with smoothed cosine below this
    margin_steps: int = 6             # ours: if < top_k components, widen the margin this many times
    margin_growth: float = 1.6        # ours: factor applied to the margin at each widening
    exclusion_m: float = 0.5          # ours: at a wider margin, ignore cells this close to accepted components
    closing_iters: int = 3            # binary closing of the kept mask (VLMaps: 3)
    min_component_cells: int = 4      # ours: drop components smaller than this (dev-house study: the paper's 4)
    connectivity: int = 2             # 1 = 4-neighbour, 2 = 8-neighbour components


@dataclass
class BaselineConfig:
    """VLMaps top-down feature grid, built from the same per-mask features LagMemo gets."""

    cell_m: float = 0.05              # grid cell edge (VLMaps: 5 cm)
    frame_stride: int = 1             # use every n-th perceived frame
    pixel_stride: int = 1             # sample every n-th pixel in u and v (VLMaps: random 1/100 of 1080x720;
                                      # our CPU frames are 160x120, so every pixel is ~19k samples)
    depth_min_m: float = 0.1          # VLMaps builder: 0.1
    depth_max_m: float = 6.0          # VLMaps builder: 6.0
    height_min_m: float = -0.05       # height band above the floor (floor_y) that enters the grid
    height_max_m: float = 1.5         # VLMaps: camera_height 1.5 m voxel extent
    obstacle_min_height_m: float = 0.1  # points above this (and inside the band) mark a cell as obstacle
    distance_weighting: bool = True   # ConceptFusion-style weight exp(-r^2 / (2 sigma^2)), r = camera distance
    distance_sigma_sq_m2: float = 0.6  # VLMaps builder: sigma_sq = 0.6
    pad_m: float = 0.5                # margin around the explore map when sizing the grid
    # its query settings: localize.vlmaps (VLMapsQueryConfig)


def validate_vlmaps_query(cfg) -> None:
    """One-line UserError for VLMaps query values (``localize.vlmaps``; run before any stage)."""
    from pipeline.errors import UserError

    if str(cfg.mode) not in QUERY_MODES:
        raise UserError(f"localize.vlmaps.mode={cfg.mode!r}: choose from {', '.join(QUERY_MODES)}")
    if int(cfg.connectivity) not in (1, 2):
        raise UserError(f"localize.vlmaps.connectivity={cfg.connectivity} must be 1 or 2 "
                        "(set it in conf/localize/*.yaml or on the command line)")


def validate_baseline(cfg) -> None:
    """One-line UserError for VLMaps values the grid builder cannot use (run before any stage)."""
    from pipeline.errors import UserError

    checks = [
        (float(cfg.cell_m) > 0, f"baseline.cell_m={cfg.cell_m} must be > 0"),
        (int(cfg.frame_stride) >= 1, f"baseline.frame_stride={cfg.frame_stride} must be >= 1"),
        (int(cfg.pixel_stride) >= 1, f"baseline.pixel_stride={cfg.pixel_stride} must be >= 1"),
        (0 <= float(cfg.depth_min_m) < float(cfg.depth_max_m),
         f"baseline.depth_min_m/depth_max_m must satisfy 0 <= min < max, got {cfg.depth_min_m}, {cfg.depth_max_m}"),
        (float(cfg.height_min_m) < float(cfg.height_max_m),
         f"baseline.height_min_m must be < height_max_m, got {cfg.height_min_m}, {cfg.height_max_m}"),
    ]
    for ok, msg in checks:
        if not ok:
            raise UserError(msg + " (set it in conf/baseline/*.yaml or on the command line)")
