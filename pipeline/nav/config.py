"""Config schema of memory-guided multi-goal navigation (``nav`` group, ``conf/nav/*.yaml``).

All lengths are metres, angles degrees, step counts agent actions. ``nav.method`` names one entry
of ``nav.methods`` (or ``all`` = every name in ``nav.compare``); each method is a small config:
where its candidates come from and whether it verifies on site.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List

#: candidate sources a method may name
CANDIDATE_SOURCES = ("lagmemo", "vlmaps", "none", "oracle_goal", "oracle_candidates")
#: candidate sources that read ground truth (the goals' true instance positions): the two ceilings
GT_CANDIDATE_SOURCES = ("oracle_goal", "oracle_candidates")
#: how a scan decides: the first frame that passes, or the best-scoring passing frame of the whole scan
SCAN_DECISIONS = ("first", "best")


@dataclass
class MethodConfig:
    """One navigation method: candidates from ``candidates`` and on-site verification on (``verify``) or
    off (every candidate passes: drive to the first reachable one, face it, STOP).

    ``candidates``: lagmemo = the memory's top-k from localize, vlmaps = the VLMaps top-k, none =
    frontier exploration only, and two ceilings that read ground truth (the goal's true instance
    positions), both ordered by ground-plane distance from the subtask's start position:
    oracle_goal = the nearest true instance as the only candidate (with ``verify: false``: the
    planner's ceiling), oracle_candidates = every true instance, nearest first (with ``verify:
    true``: the verifier decides, the verifier's ceiling)."""

    candidates: str = "lagmemo"
    verify: bool = True


def _default_methods() -> Dict[str, MethodConfig]:
    return {
        "lagmemo": MethodConfig("lagmemo", True),
        "vlmaps": MethodConfig("vlmaps", True),
        "frontier": MethodConfig("none", True),
        "lagmemo_noverify": MethodConfig("lagmemo", False),
        "oracle_goal": MethodConfig("oracle_goal", False),
        "oracle_candidates": MethodConfig("oracle_candidates", True),
    }


@dataclass
class MapConfig:
    """Online obstacle / explored map (5 cm cells, the exploration's grid), from depth only."""

    ray_stride: int = 2               # every n-th depth pixel (both axes) per navigation step
    collision_width_m: float = 0.2    # a blocked forward move marks this wide a strip ahead as an obstacle
    unknown_traversable: bool = True  # plan through unexplored cells (optimistic)
    plan_margin_m: float = 0.0        # planning dilation = base radius + this (clearance; dev study conf/tune/nav/planner.yaml)
    relaxed_radius_frac: float = 0.5  # fallback plan: obstacles dilated by this x the base radius only
    # no path even on the relaxed map (or no reachable frontier): drop the collision marks, which can wall the
    # agent into a pocket its depth map shows open, and plan again (once per drive / frontier search)
    forget_collisions: bool = False


@dataclass
class PlannerConfig:
    """Fast-marching planner (scikit-fmm) on the traversable cells of the online map."""

    ring_min_cells: float = 4.0       # short-term goal: the best cell on a ring this far out ...
    ring_max_cells: float = 5.0       # ... to this far (cells)
    turn_tol_deg: float = 20.0        # turn while the heading error exceeds this (deg; dev study conf/tune/nav/follow.yaml)
    lookahead_m: float = 0.0          # > 0: aim at the farthest descent-path cell this close that is in straight sight (0 = the ring)
    reach_m: float = 0.2              # a goal cell set counts as reached within this geodesic distance
    replan_lookahead_m: float = 3.0   # replan when a newly blocked cell lies on the descent path this far ahead (0 = all of it)
    crop_margin_m: float = 3.0        # FMM window: goal cells and agent grown by this (whole map if no path inside)
    stuck_collisions: int = 3         # consecutive blocked forward moves before a recovery manoeuvre
    recovery_turn_deg: float = 90.0   # recovery: turn this much (alternating sides), then one forward


#: on-site verification rules: object hypotheses at the candidate | the best mask of a 12-turn scan
VERIFY_RULES = ("hypothesis", "frame")
IMAGE_QUERIES = ("whole", "central", "mean")
PICKS = ("best", "nearest")
FUSIONS = ("mean", "score_mean")

#: the distractor names of the hypothesis verifier: VLMaps' Matterport3D category list (mp3dcat without
#: "void"), the same words the VLMaps baseline's labels mode competes against
MP3D_NAMES = ["wall", "floor", "chair", "door", "table", "picture", "cabinet", "cushion", "window", "sofa", "bed",
              "curtain", "chest of drawers", "plant", "sink", "stairs", "ceiling", "toilet", "stool", "towel",
              "mirror", "tv monitor", "shower", "column", "bathtub", "counter", "fireplace", "lighting", "beam",
              "railing", "shelving", "blinds", "gym equipment", "seating", "board panel", "furniture", "appliances",
              "clothes", "objects", "misc"]


@dataclass
class PerModality:
    """One value per goal modality."""

    object: float = 0.0
    text: float = 0.0
    image: float = 0.0


@dataclass
class VerifyConfig:
    """On-site verification of a goal (no ground truth: pixels, depth, the agent's pose, the query).

    ``rule=hypothesis`` (:class:`pipeline.nav.verify.ObjectVerifier`): frames that look at the candidate,
    masks gated to its position, one fused object hypothesis per candidate, decided relative to distractor
    names and together with the memory's score; its values come from the dev-house candidate study
    (``python -m pipeline.nav.onsite_study``, docs/navigation.md). ``rule=frame``: the best mask of every
    frame of a ``scan_turns`` scan against ``text_threshold`` / ``image_threshold`` (the per-frame
    calibration study ``python -m pipeline.nav.calibrate``); with ``frame_gate`` the best of the masks that
    lie at the candidate (``gate_m``)."""

    rule: str = "frame"               # hypothesis | frame (the dev navigation study conf/tune/nav/onsite.yaml)
    # -- hypothesis rule
    gate_m: float = 1.2               # a mask belongs to the candidate when its median point lies this close (ground plane)
    occlusion_tol_m: float = 0.5      # the candidate is hidden when the frame's depth there is this much nearer
    edge_margin_px: float = 4.0       # the candidate must project this far inside the image
    view_m: float = 2.5               # approach frames within this of the candidate join its hypothesis
    look_turns: int = 1               # on arrival: face the candidate, then this many turns to each side
    reposition_m: float = 1.5         # not in view on arrival: move to a cell this close that the map says sees it
    object_radius_m: float = 0.3      # line of sight on the map: occupied cells this close to the candidate are the object
    distractors: List[str] = field(default_factory=lambda: list(MP3D_NAMES))
    same_label_cos: float = 0.7       # distractor names this close to the query name the goal (dropped)
    image_query: str = "mean"         # image goals: whole picture | central object | mean of both
    pick: str = "best"                # per frame, the gated mask with the best score | nearest to the candidate
    fusion: str = "mean"              # views fused by the mean feature | the mean of the views' scores
    distractor_weight: PerModality = field(default_factory=lambda: PerModality(1.0, 1.0, 0.0))
    accept: PerModality = field(default_factory=lambda: PerModality(0.0941, 0.0615, 0.8901))    # combined score threshold
    memory_weight: float = 0.5        # combined = on-site + this x (candidate's memory score - the list's best)
    floor_margin: float = 0.1         # no candidate passed: return to the best visited one within this of the threshold
    frontier_min_views: int = 2       # frontier search accepts an object seen (gated) in this many frames
    # budget return: when the steps left only just cover the walk back to the best-scoring object seen so far
    # (a visited candidate or a frontier hypothesis), walk there and STOP instead of spending the budget
    # (a forced end fails under the primary rule; a stop at the best guess may not). false = keep searching.
    budget_return: bool = False
    return_path_factor: float = 1.3   # steps per forward step of the geodesic distance back (turns on the way; a priori)
    return_margin_steps: int = 8      # plus this many (facing the object: up to 180 deg / turn_deg turns)
    # -- frame rule (and the per-frame calibration study)
    frame_gate: bool = True           # at a candidate, only masks whose median point lies within gate_m of it count
                                      # (the stop goes to that object); frontier search and image_mode=orb stay ungated
    # no gated scan passed: return to the candidate whose best gated mask scored highest (outcome best_visited)
    # when that score lies within frame_floor_margin (cosine) of the modality's threshold, before frontier search
    frame_return: bool = False
    frame_floor_margin: float = 0.05
    # the memory in the frame rule's decision: at the candidate of memory rank k (1 = the memory's best) the
    # modality's threshold rises by (k - 1) x this (cosine; embedding scores only, not image_mode=orb), so a
    # candidate the memory ranks low needs a clearer view to pass. 0 = the scan alone decides
    frame_rank_step: PerModality = field(default_factory=PerModality)
    text_threshold: float = 0.148     # object / text goals: min cosine(mask feature, query embedding)
    min_mask_frac: float = 0.004      # masks smaller than this fraction of the frame are ignored
    max_depth_m: float = 3.5          # a match must lie this close (median mask depth)
    image_mode: str = "embedding"     # image goals: orb (local features + RANSAC) | embedding (tinyvlm)
    image_threshold: float = 0.56     # image goals, embedding mode: min cosine(mask feature, goal image embedding)
    orb_features: int = 500           # ORB keypoints per image
    orb_upscale: float = 4.0          # both images are resized by this before ORB (low-res renders)
    orb_patch: int = 15               # ORB patch size = edge threshold (pixels after upscaling)
    orb_ratio: float = 0.75           # Lowe ratio test
    orb_min_inliers: int = 12         # homography RANSAC inliers needed to accept
    ransac_px: float = 4.0            # RANSAC reprojection threshold (pixels after upscaling)


@dataclass
class CalibrateConfig:
    """Dev-house calibration study of the verifier (``python -m pipeline.nav.calibrate``, a scorer-side
    analysis: ground truth places the camera and labels frames, the scores are the verifier's own).
    Frames are rendered by the navigation simulator from navigable cells ``dist_min_m``-``dist_max_m``
    from an instance's centre (ground plane), facing it."""

    pos_frames: int = 3               # positive frames per goal (views of its target instances)
    neg_instances: int = 3            # negatives: one view of each of this many nearest other-category instances
    room_frames: int = 1              # negatives: this many frames of the target's room not showing any target
    dist_min_m: float = 0.9           # camera distance from the viewed instance's centre (ground plane) ...
    dist_max_m: float = 1.6           # ... up to this
    min_visible_frac: float = 0.004   # a view "shows" an instance with at least this share of its pixels (= verify.min_mask_frac)
    max_target_frac: float = 0.0      # a negative frame shows at most this share of target pixels
    tries: int = 24                   # candidate cells rendered per wanted view before giving up
    max_goals: int = 0                # calibrate on the first n goals of each house (0 = all)
    scan_pos: int = 2                 # scan study: scans per goal from target views (positives) ...
    scan_neg: int = 2                 # ... and from views of the nearest other-category instances > nav.indexing_m from every target
    seed: int = 0                     # cell / heading sampling


@dataclass
class NavConfig:
    """Memory-guided multi-goal navigation (see pipeline/nav/__init__.py)."""

    method: str = "all"               # one key of `methods`, or all = every name in `compare`
    # the methods nav.method=all runs, in report order
    compare: List[str] = field(default_factory=lambda: ["lagmemo", "vlmaps", "frontier", "lagmemo_noverify",
                                                         "oracle_goal", "oracle_candidates"])
    methods: Dict[str, MethodConfig] = field(default_factory=_default_methods)   # name -> {candidates, verify}
    max_steps: int = 200              # per subtask; spent without STOP = a forced stop (a failure under every rule but lenient)
    start_seed: int = 0               # episode start poses: drawn from (start_seed, scene.seed, episode), the same for every method
    top_k: int = 5                    # candidates per query, in rank order
    approach_m: float = 0.5           # drive to traversable cells within this of a candidate (ground plane)
    approach_max_m: float = 1.5       # widen the approach ring up to this when no traversable cell is that close
    scan_m: float = 1.2               # within this of a candidate: scan
    scan_turns: int = 12              # the scan: this many turns of turn_deg
    scan_decision: str = "first"      # first: accept the first passing scan frame | best: scan all, take the best passing one
    stop_near_m: float = 0.6          # verified goal: stop at a traversable cell this close to the matched object
    frontier_verify_every: int = 1    # frontier search: verify every n-th frame
    frontier_reached_m: float = 0.4   # a frontier goal counts as reached this close
    revisit_m: float = 1.5            # no frontier left: drive to explored cells farther than this from the path so far
    max_episodes: int = 0             # run only the first n episodes (0 = all)
    max_subtasks: int = 0             # run only the first n subtasks of each episode (0 = all)
    workers: int = 0                  # processes over (method, episode) runs; 0 = runtime.workers, 1 = in process (same results)
    map: MapConfig = field(default_factory=MapConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    verify: VerifyConfig = field(default_factory=VerifyConfig)
    calibrate: CalibrateConfig = field(default_factory=CalibrateConfig)   # the verifier's dev-house study only
    # scoring (score_nav; the ground truth is read there only)
    success_m: float = 1.0            # primary (LagMemo): STOP within this geodesic distance of the target's footprint
    success_strict_m: float = 0.25    # GOAT-Bench: STOP within this geodesic distance of a view point
    success_lenient_m: float = 1.0    # lenient (the earlier rule): any stop, forced ones too, this close to a view point
    view_radius_m: float = 1.0        # view points: navigable cells within this of the footprint ...
    view_samples: int = 9             # ... that see the instance (rays to this many points of its box)
    indexing_m: float = 1.5           # a candidate this close to a target counts as a correct candidate
    plot_subtasks: int = 3            # pictures: this many subtasks per method


def method_names(nav) -> list[str]:
    """The methods a run navigates: ``nav.method`` or, for ``all``, ``nav.compare``."""
    m = str(nav.method)
    return [str(x) for x in nav.compare] if m == "all" else [m]


def reads_ground_truth(method_cfg) -> bool:
    """True for methods fed ground truth at run time (the oracles' candidates are true instance positions)."""
    return str(method_cfg.candidates) in GT_CANDIDATE_SOURCES


def ground_truth_methods(methods) -> list[str]:
    """Names in ``methods`` (name -> MethodConfig, e.g. ``nav.methods``) that read ground truth."""
    return [str(n) for n, mc in methods.items() if reads_ground_truth(mc)]


def require_no_ground_truth(methods, names, where: str) -> None:
    """UserError when one of ``names`` reads ground truth (``methods`` = ``nav.methods``): a check that
    claims "no ground truth at run time" (or chooses a setting) must not include the ceilings."""
    from pipeline.errors import UserError

    bad = [str(n) for n in names if str(n) in methods and reads_ground_truth(methods[str(n)])]
    if bad:
        raise UserError(f"{where}: {', '.join(bad)} read ground truth (candidates "
                        f"{', '.join(sorted({str(methods[b].candidates) for b in bad}))}); leave them out")


def candidate_order(source: str) -> tuple[str, int]:
    """(order, keep) of a candidate source: ``rank`` (as given) or ``nearest`` (ground-plane distance
    from the subtask's start position), then the first ``keep`` (0 = all)."""
    if source == "oracle_goal":
        return "nearest", 1
    if source == "oracle_candidates":
        return "nearest", 0
    return "rank", 0


def validate_nav(nav) -> None:
    """One-line UserError for navigation values the agent cannot use (before any stage runs)."""
    from pipeline.errors import UserError

    known = list(nav.methods)
    for m in method_names(nav):
        if m not in known:
            raise UserError(f"nav.method={m!r} is unknown; choose one of {', '.join(known)} or all "
                            "(methods are defined under nav.methods in conf/nav/*.yaml)")
        src = str(nav.methods[m].candidates)
        if src not in CANDIDATE_SOURCES:
            raise UserError(f"nav.methods.{m}.candidates={src!r} is unknown; choose one of {', '.join(CANDIDATE_SOURCES)}"
                            + (" (the ceilings are oracle_goal and oracle_candidates)" if src == "oracle" else ""))
        if src == "oracle_goal" and bool(nav.methods[m].verify):
            raise UserError(f"nav.methods.{m}: candidates=oracle_goal is the planner's ceiling (verification always "
                            "passes); set verify: false, or use candidates=oracle_candidates to let the verifier decide")
    checks = [
        (int(nav.max_steps) >= 1, f"nav.max_steps={nav.max_steps} must be >= 1"),
        (int(nav.top_k) >= 1, f"nav.top_k={nav.top_k} must be >= 1"),
        (0 < float(nav.approach_m) <= float(nav.approach_max_m), "nav.approach_m must satisfy 0 < approach_m <= approach_max_m"),
        (float(nav.scan_m) > 0, f"nav.scan_m={nav.scan_m} must be > 0"),
        (int(nav.scan_turns) >= 1, f"nav.scan_turns={nav.scan_turns} must be >= 1"),
        (str(nav.scan_decision) in SCAN_DECISIONS,
         f"nav.scan_decision={nav.scan_decision!r} is unknown; choose one of {', '.join(SCAN_DECISIONS)}"),
        (int(nav.frontier_verify_every) >= 1, f"nav.frontier_verify_every={nav.frontier_verify_every} must be >= 1"),
        (int(nav.max_episodes) >= 0 and int(nav.max_subtasks) >= 0, "nav.max_episodes / max_subtasks must be >= 0"),
        (int(nav.workers) >= 0, f"nav.workers={nav.workers} must be >= 0"),
        (0 < float(nav.planner.ring_min_cells) <= float(nav.planner.ring_max_cells),
         "nav.planner.ring_min_cells must satisfy 0 < ring_min_cells <= ring_max_cells"),
        (int(nav.map.ray_stride) >= 1, f"nav.map.ray_stride={nav.map.ray_stride} must be >= 1"),
        (str(nav.verify.rule) in VERIFY_RULES,
         f"nav.verify.rule={nav.verify.rule!r} is unknown; choose one of {', '.join(VERIFY_RULES)}"),
        (str(nav.verify.image_query) in IMAGE_QUERIES,
         f"nav.verify.image_query={nav.verify.image_query!r} is unknown; choose one of {', '.join(IMAGE_QUERIES)}"),
        (str(nav.verify.pick) in PICKS, f"nav.verify.pick={nav.verify.pick!r} is unknown; choose one of {', '.join(PICKS)}"),
        (str(nav.verify.fusion) in FUSIONS,
         f"nav.verify.fusion={nav.verify.fusion!r} is unknown; choose one of {', '.join(FUSIONS)}"),
        (float(nav.verify.gate_m) > 0 and float(nav.verify.view_m) >= 0 and int(nav.verify.look_turns) >= 0,
         "nav.verify.gate_m must be > 0, view_m >= 0 and look_turns >= 0"),
        (min(float(nav.verify.frame_rank_step[m]) for m in ("object", "text", "image")) >= 0,
         "nav.verify.frame_rank_step must be >= 0 for every modality"),
        (int(nav.verify.frontier_min_views) >= 1, f"nav.verify.frontier_min_views={nav.verify.frontier_min_views} must be >= 1"),
        (str(nav.verify.image_mode) in ("orb", "embedding"),
         f"nav.verify.image_mode={nav.verify.image_mode!r} is unknown; choose orb or embedding"),
        (float(nav.success_m) > 0 and float(nav.success_strict_m) > 0 and float(nav.success_lenient_m) > 0,
         "nav.success_m / success_strict_m / success_lenient_m must be > 0"),
        (int(nav.planner.stuck_collisions) >= 1, f"nav.planner.stuck_collisions={nav.planner.stuck_collisions} must be >= 1"),
    ]
    for ok, msg in checks:
        if not ok:
            raise UserError(f"{msg} (set it in conf/nav/*.yaml or on the command line)")
