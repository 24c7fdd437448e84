"""Config schema of goal localisation and scoring."""

from dataclasses import dataclass, field
from typing import Any, Dict, List

from pipeline.baselines.config import VLMapsQueryConfig
from pipeline.memory.config import QueryConfig


@dataclass
class ModalityQueryConfig:
    """One goal modality's query settings: keys of ``localize.lagmemo`` (QueryConfig) / ``localize.vlmaps``
    (VLMapsQueryConfig) that differ from those base settings; empty = the base. Keys are added with
    Hydra's ``++``: ``++localize.by_modality.text.vlmaps.mode=threshold``."""

    lagmemo: Dict[str, Any] = field(default_factory=dict)
    vlmaps: Dict[str, Any] = field(default_factory=dict)


@dataclass
class ByModalityConfig:
    """Per goal modality, the settings each method queries with (chosen on dev houses, conf/tune/*.yaml)."""

    # the dev-house studies' per-modality choices (benchmarks/results/tune_vlmaps.md; LagMemo kept its overall choice)
    object: ModalityQueryConfig = field(default_factory=lambda: ModalityQueryConfig(
        vlmaps={"mode": "labels", "closing_iters": 0, "min_component_cells": 4}))
    text: ModalityQueryConfig = field(default_factory=ModalityQueryConfig)
    image: ModalityQueryConfig = field(default_factory=lambda: ModalityQueryConfig(
        vlmaps={"mode": "threshold", "threshold_margin": 0.10, "min_component_cells": 4}))


@dataclass
class LocalizeConfig:
    """Goal encoding and querying of every method.

    Every setting that only affects querying lives here (``lagmemo``: the memory's query rule,
    ``vlmaps``: the grid's heat-map query), so it enters the ``localize`` key only: a sweep over
    it recomputes localize and score and reuses the memory and the VLMaps grid."""

    top_k: int = 5                    # predictions per goal and method
    # "lagmemo" = the memory input (named from its attrs: lagmemo, lagmemo-no-keyframes, ...); "vlmaps" = the grid.
    methods: list = field(default_factory=lambda: ["lagmemo", "vlmaps"])
    object_template: str = "{}"       # text given to encode_text for an object goal ({} = the goal's query words, never its category)
    lagmemo: QueryConfig = field(default_factory=QueryConfig)
    vlmaps: VLMapsQueryConfig = field(default_factory=VLMapsQueryConfig)
    # a goal of modality m is queried with lagmemo / vlmaps updated by by_modality.<m>.<method> (empty = as above)
    by_modality: ByModalityConfig = field(default_factory=ByModalityConfig)
    # candidates.parquet (navigation's candidate lists): this many per method and goal, ground-plane (x, z)
    # positions at least candidate_spacing_m apart, whenever the map holds that many
    nav_candidates: int = 5
    candidate_spacing_m: float = 1.0


@dataclass
class FailureConfig:
    """When is the right instance 'in the memory at all' (failure breakdown of LagMemo misses)."""

    box_margin_m: float = 0.1         # grow the ground-truth box by this on every side
    min_gaussians: int = 3            # an entry holds the instance only with at least this many Gaussian means inside ...
    hold_share: float = 0.5           # ... and at least this share of all its Gaussians inside
    near_rank: int = 20               # misses whose best holding entry ranks top_k+1..near_rank: ranked_6_20
    point_radius_m: float = 0.5       # without boxes (GOAT-Core): a sphere of this radius around each position


@dataclass
class PlotConfig:
    goals_per_modality: int = 3       # goals drawn on the top-down prediction map, per modality
    dpi: int = 110


@dataclass
class PowerConfig:
    """Sizing of the evaluation (``pipeline.eval.stats.houses_for_power``): houses for ``power`` to detect an
    average gap of ``delta`` at level ``alpha`` (two-sided paired t over house gaps), per-house sd ``sd``."""

    sd: float = 0.087                  # per-house sd of the LagMemo - VLMaps gap, measured on 13 test houses
    delta: float = 0.05                # a 5-point average gap
    alpha: float = 0.05
    power: float = 0.8


@dataclass
class EvaluationConfig:
    """`make evaluate` (``python -m pipeline.eval.evaluate``): many houses, chance baselines, paired statistics.

    Not read by any stage (a change re-keys ``score`` only, which is cheap)."""

    scene: str = "eval_house"          # scene config of every house (size and layout drawn from the seed)
    split: str = "test"                # houses: the first n_houses seeds of this split (pipeline/world/splits.py)
    # houses_for_power(power.sd, power.delta, power.alpha, power.power) = 26 (tests check the two agree)
    n_houses: int = 26
    seeds: List[int] = field(default_factory=list)  # explicit house seeds instead (must lie in `split`)
    # extra multirun overrides; two codebook seeds per house, averaged per goal in the headline
    sweep: List[str] = field(default_factory=lambda: ["memory.seed=0,1"])
    launcher: str = "local_parallel"   # hydra/launcher of the multirun (cluster = SLURM via submitit)
    methods: List[str] = field(default_factory=lambda: ["lagmemo", "vlmaps"])  # paired difference A - B
    n_boot: int = 10000                # bootstrap resamples of the houses
    ci: float = 0.95                   # confidence level of every interval
    boot_seed: int = 0                 # bootstrap seed
    perm_exact_max: int = 20           # sign-flip test: exact enumeration up to this many houses ...
    perm_n_mc: int = 100000            # ... Monte Carlo sign vectors beyond
    perm_seed: int = 0                 # Monte Carlo sign-flip seed
    power: PowerConfig = field(default_factory=PowerConfig)
    chance_points: int = 5             # points of both chance baselines (= top_k)
    layout_iters: int = 50             # Lloyd iterations of the fixed layout (k-means of the navigable cells)
    # navigation half (`make evaluate-nav`, pipeline/eval/evaluate_nav.py): score_nav over the test houses
    nav_n_houses: int = 13             # the first 13 test houses ...
    nav_seeds: List[int] = field(default_factory=list)  # ... or these explicit seeds (must lie in `split`)
    nav_methods: List[str] = field(default_factory=lambda: ["lagmemo", "vlmaps", "frontier"])  # first = A of every pair
    # the ablation and the two ceilings (read ground truth), a second multirun on the first nav_ablation_houses
    nav_ablations: List[str] = field(default_factory=lambda: ["lagmemo_noverify", "oracle_goal", "oracle_candidates"])
    nav_ablation_houses: int = 13      # the first this many of the navigation houses: all 13 (0 = no ablation run)
    nav_sweep: List[str] = field(default_factory=list)  # extra multirun overrides of both navigation multiruns


@dataclass
class EvalConfig:
    """Scoring: success if any of the top-k predictions is within the radius on the ground plane (x, z)."""

    success_radius_m: float = 1.5     # GOAT-Core reference evaluation
    top_k: int = 5                    # a goal succeeds when one of its top-k predictions is within the radius
    failure: FailureConfig = field(default_factory=FailureConfig)
    plot: PlotConfig = field(default_factory=PlotConfig)
    evaluate: EvaluationConfig = field(default_factory=EvaluationConfig)


def validate_localize(cfg) -> None:
    """One-line UserError for localize values (run before any stage)."""
    from pipeline.errors import UserError

    if int(cfg.top_k) < 1:
        raise UserError(f"localize.top_k={cfg.top_k} must be >= 1")
    bad = [m for m in cfg.methods if m not in ("lagmemo", "vlmaps")]
    if bad or not len(cfg.methods):
        raise UserError(f"localize.methods={list(cfg.methods)}: choose one or more of lagmemo, vlmaps")
    if str(cfg.lagmemo.location) not in ("mean", "mode"):
        raise UserError(f"localize.lagmemo.location must be mean or mode, got {cfg.lagmemo.location!r}")
    if not float(cfg.lagmemo.nms_radius) >= 0 or not float(cfg.lagmemo.mode_cell_m) > 0:
        raise UserError(f"localize.lagmemo.nms_radius={cfg.lagmemo.nms_radius} must be >= 0 and mode_cell_m="
                        f"{cfg.lagmemo.mode_cell_m} > 0")
    if int(cfg.nav_candidates) < 1 or not float(cfg.candidate_spacing_m) >= 0:
        raise UserError(f"localize.nav_candidates={cfg.nav_candidates} must be >= 1 and candidate_spacing_m="
                        f"{cfg.candidate_spacing_m} >= 0")
    from pipeline.baselines.config import validate_vlmaps_query

    validate_vlmaps_query(cfg.vlmaps)
    for m in MODALITIES:
        validate_vlmaps_query(modality_query(cfg, "vlmaps", m))
        q = modality_query(cfg, "lagmemo", m)
        if str(q.location) not in ("mean", "mode") or not float(q.nms_radius) >= 0:
            raise UserError(f"localize.by_modality.{m}.lagmemo: location={q.location!r} must be mean or mode and "
                            f"nms_radius={q.nms_radius} >= 0")


MODALITIES = ("object", "text", "image")


def modality_query(cfg, method: str, modality: str):
    """The query config a goal of ``modality`` is answered with by ``method`` (``lagmemo``: a
    :class:`QueryConfig`, ``vlmaps``: a :class:`VLMapsQueryConfig`): ``localize.<method>`` updated by
    ``localize.by_modality.<modality>.<method>``. ``cfg``: the ``localize`` node (or a dict). Unknown keys
    are a UserError."""
    import dataclasses

    from omegaconf import OmegaConf

    from pipeline.errors import UserError

    schema = {"lagmemo": QueryConfig, "vlmaps": VLMapsQueryConfig}[method]
    get = (lambda n, k, d=None: n.get(k, d)) if isinstance(cfg, dict) else (lambda n, k, d=None: getattr(n, k, d))
    base = get(cfg, method)
    by = get(cfg, "by_modality")
    over = {}
    if by is not None:
        node = get(by, modality)
        node = get(node, method) if node is not None else None
        if node is not None:
            over = OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else dict(node)
    names = {f.name for f in dataclasses.fields(schema)}
    bad = sorted(set(over) - names)
    if bad:
        raise UserError(f"localize.by_modality.{modality}.{method}: unknown keys {bad}; use keys of localize.{method} "
                        f"({schema.__name__})")
    merged = OmegaConf.merge(OmegaConf.structured(schema), base if base is not None else {}, over)
    return OmegaConf.to_object(merged)


def validate_eval(cfg) -> None:
    """One-line UserError for scoring values (run before any stage)."""
    from pipeline.errors import UserError

    if not float(cfg.success_radius_m) > 0:
        raise UserError(f"eval.success_radius_m={cfg.success_radius_m} must be > 0")
    if int(cfg.top_k) < 1:
        raise UserError(f"eval.top_k={cfg.top_k} must be >= 1")
