"""Config schema of perception: segmenter and vision-language encoder backends.

``segmenter`` picks how a frame becomes instance masks (``sim`` | ``classical`` |
``sam``), ``encoder`` how a mask becomes a language-aligned feature
(``sim_vlm`` | ``open_clip``). Every number of every backend lives in the nested
dataclasses below; ``conf/perception/default.yaml`` (offline: classical + tinyvlm, the
dataclass defaults), ``sim.yaml`` (the ground-truth-fed sim + sim_vlm ablation),
``real.yaml`` (sam + open_clip, the paper setup) and ``fast.yaml`` set them.
The sensor card ``docs/perception.md`` documents what the ``sim_vlm`` numbers
mean and how they were calibrated (``python -m pipeline.perception.calibrate``).

Pixel thresholds are in pixels of the frames the segmenter sees (the explore
frames; 160x120 on the CPU default) unless the name says otherwise.
"""

from dataclasses import dataclass, field


@dataclass
class SimSegmenterConfig:
    """Error model applied to the simulator's instance buffer (``segmenter=sim``).

    Applied in this order: drop, merge, split, erode; then masks smaller than
    ``min_area_px`` are removed. Random draws are seeded by ``perception.seed``
    and the frame content, so the same frame always gives the same masks.
    """

    min_area_px: int = 20          # instances (and final masks) smaller than this are dropped
    max_depth_m: float = 4.5       # instances whose mean valid depth is beyond this are dropped
    drop_prob: float = 0.03        # extra random drop of any instance, per frame
    merge_prob: float = 0.05       # per touching pair of instances: merged into one mask
    split_prob: float = 0.10       # per mask larger than split_min_frac: split in two
    split_min_frac: float = 0.15   # fraction of the image a mask must cover to be split
    erode_px: int = 1              # boundary pixels removed from every mask (4-neighbourhood)
    score_clean: float = 0.95      # score of an unmodified mask
    score_merged: float = 0.6      # score of a mask made of several instances
    score_split: float = 0.75      # score of each half of a split mask


@dataclass
class ClassicalSegmenterConfig:
    """Weights-free graph-based RGB-D segmentation (``segmenter=classical``).

    Edge weight between 4-neighbours: the Euclidean norm of
    (colour difference / colour_scale, relative depth jump / depth_rel_scale,
    (1 - cos normal angle) / normal_scale). Edges below ``pre_merge`` are merged
    unconditionally, then Felzenszwalb's criterion (w <= Int(C) + k / |C|) runs
    on the region graph, then regions below ``min_size_px`` are merged into
    their most similar neighbour. Never reads the instance buffer.
    """

    colour_scale: float = 6.0      # CIELAB units that count as one unit of edge weight
    depth_rel_scale: float = 0.04  # relative depth jump |dz| / z that counts as one unit
    normal_scale: float = 0.15     # (1 - cos angle) between normals that counts as one unit
    blur_sigma: float = 0.0        # Gaussian blur of the colour image before edges (pixels)
    pre_merge: float = 0.35        # edges below this weight are merged before the region graph
    k: float = 60.0                # Felzenszwalb scale: larger gives larger regions (pixels)
    min_size_px: int = 25          # regions smaller than this are merged into a neighbour
    min_area_px: int = 20          # regions still smaller than this after merging are dropped
    hfov_deg: float = 79.0         # camera field of view for normals when no intrinsics are given


@dataclass
class SamConfig:
    """segment-anything automatic mask generator (``segmenter=sam``); reference settings."""

    model_type: str = "vit_h"       # vit_b | vit_l | vit_h
    checkpoint: str = ""            # local path, e.g. sam_vit_h_4b8939.pth
    points_per_side: int = 32
    points_per_batch: int = 64
    pred_iou_thresh: float = 0.7
    stability_score_thresh: float = 0.85
    box_nms_thresh: float = 0.7
    crop_n_layers: int = 0
    min_mask_region_area: int = 100  # SAM's own hole/island removal (pixels)
    min_mask_px: int = 50            # reference pipeline: drop masks smaller than this
    mask_nms_iou: float = 0.8        # mask-level NMS: drop a mask overlapping a better one by more
    max_side: int = 0                # 0 = full resolution; else downscale the long side before SAM


@dataclass
class OpenClipConfig:
    """open_clip image/text encoder (``encoder=open_clip``). Paper: ViT-B-16 / laion2b_s34b_b88k."""

    model: str = "ViT-B-16"
    pretrained: str = "laion2b_s34b_b88k"  # open_clip pretrained tag (looked up offline in cache_dir)
    checkpoint: str = ""                   # local weights file; overrides `pretrained` when set
    cache_dir: str = ""                    # open_clip / Hugging Face cache; "" = their default
    batch_size: int = 32                   # masks per forward pass
    crop_margin: float = 0.1               # bbox margin around the mask, fraction of its side
    fp16_on_cuda: bool = True


@dataclass
class SimVLMConfig:
    """Simulated vision-language sensor in the all-MiniLM-L6-v2 text space (``encoder=sim_vlm``).

    Instance embedding: text embedding of ``instance_template`` filled with the
    instance's category and attributes, plus a fixed per-instance perturbation of
    norm ``instance_jitter`` (so instances of one category differ), normalised.
    Mask feature: normalised pixel-overlap-weighted mix of the embeddings of the
    instances under the mask, plus isotropic noise of norm

        sigma = base_noise + small_noise * max(0, log2(ref_area_frac / area_frac))
              + far_noise * max(0, depth - ref_depth_m) + trunc_noise * truncation

    (capped at ``max_noise``), normalised. With probability ``confusion_prob`` the
    dominant instance is seen as one of the ``confusion_top_k`` most similar categories
    instead (drawn with a softmax over text similarity at ``confusion_temperature``).
    Calibration and measured numbers: docs/perception.md.
    """

    instance_template: str = "{attributes} {category}"
    instance_jitter: float = 0.45
    base_noise: float = 1.0
    small_noise: float = 0.8       # per halving of the area below ref_area_frac
    ref_area_frac: float = 0.05    # masks covering at least this fraction of the image get no size noise
    far_noise: float = 0.15        # per metre of mean depth beyond ref_depth_m
    ref_depth_m: float = 2.0
    trunc_noise: float = 0.4       # times the truncation (share of the mask outline on the image border)
    max_noise: float = 4.0
    confusion_prob: float = 0.1
    confusion_temperature: float = 0.05
    confusion_top_k: int = 5            # confusions go to one of the k most text-similar categories
    # image goals (encode_image): instances weighted by a Gaussian centre prior
    image_center_sigma: float = 0.3     # std of the prior, fraction of the image diagonal
    image_structure_weight: float = 0.1  # walls / floor / ceiling count this much
    catalogue: list[str] = field(default_factory=list)  # extra confusion candidates besides the scene's categories


@dataclass
class TinyVLMConfig:
    """The offline learned vision-language model (``encoder=tinyvlm``): a small CNN image tower
    locked to the frozen all-MiniLM-L6-v2 text tower (``pipeline/perception/tinyvlm.py``).

    Sees pixels and depth only: a mask is cut out with the open_clip backend's masked crop
    (``clip.masked_crop``: bbox + ``crop_margin``, outside black, padded square) at
    ``crop_size`` pixels, plus its mask as a fourth channel and 9 geometry numbers (bbox
    position and size as image fractions, fill, median depth, metric size). Image goals: the
    whole image the same way. The weights file must have ``weights_sha256`` (so a new training
    run is a new config and a new cache key); model card: docs/perception.md.
    """

    weights: str = "pipeline/perception/weights/tinyvlm.pt"  # relative to the repository root
    weights_sha256: str = "03e57ca9cc5842fcea03d9f5eee309b4cf5b2542f20e98b032f56001ccb96741"
    batch_size: int = 256          # crops per forward pass


@dataclass
class TinyVLMTrainConfig:
    """Training of the tinyvlm image tower (``python -m pipeline.perception.train_tinyvlm``;
    YAML ``conf/perception/train/tinyvlm.yaml``). Renders TRAIN-split houses only
    (``pipeline.world.splits``); ground truth (instance buffers, attributes) builds the data.
    """

    n_houses: int = 80             # the first n train seeds (100000, 100001, ...)
    views_per_house: int = 64      # random navigable views per house (camera as scene.camera)
    goal_views_per_house: int = 8  # goal-style views of random targets (goal camera), whole image
    pitch_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, -30.0, 30.0])  # drawn uniformly
    min_px: int = 20               # smallest ground-truth mask used (pixels at 160x120)
    crop_size: int = 24            # side of the square crop (pixels)
    crop_margin: float = 0.1       # bbox margin, fraction of its side (as open_clip)
    context: float = 2.0           # > 0: a second, unmasked crop of the bbox grown this many times (8 channels)
    width: int = 48                # channels of the first conv stage (x2 per stage, 4 stages)
    epochs: int = 12
    schedule: str = "cosine"       # learning-rate schedule: onecycle | cosine (5 % warm-up)
    early_stop: int = 3            # > 0: keep the epoch with the best check-seed top-1, stop after this many worse
    augment: str = "basic"         # basic: flip + brightness | strong: + colour, scale / shift and mask jitter
    colour_jitter: float = 0.1     # strong: per-channel gain x U(1 - j, 1 + j)
    scale_jitter: float = 0.15     # strong: zoom into the crop by up to this fraction, shifted at random
    mask_morph: float = 0.2        # strong: probability of a 1-px mask erosion, and the same of a dilation
    mask_source: str = "gt"        # gt | segmenter (the classical segmenter's masks, majority-labelled) | both
    segment_purity: float = 0.5    # segmenter masks: share of pixels of the majority instance to keep a mask
    batch_instances: int = 64      # P instances per batch ...
    batch_views: int = 4           # ... x K views each
    lr: float = 3e-3
    weight_decay: float = 1e-4
    instance_weight: float = 0.5   # weight of the instance-identity (SupCon) loss
    instance_temperature: float = 0.1
    hard_negative_categories: int = 2  # text-nearest other categories added per caption as negatives
    templates: list[str] = field(default_factory=lambda: [
        "{category}", "a photo of a {colour} {category}", "a {material} {category}",
        "the {colour} {material} {category}", "a {category} in the {room}",
    ])
    # Held-out vocabulary: instances of the catalogue's "unseen" split still appear in the
    # training views but their captions name them by this generic word, never by their category.
    unseen_word: str = "object"
    seed: int = 0
    threads: int = 2               # torch threads
    check_seed: int = 199999       # a train seed never used for training: the card's small fixed check set
    check_views: int = 8


@dataclass
class PreviewConfig:
    """Preview pictures (masks overlaid, nearest catalogue category per mask)."""

    n_frames: int = 6              # evenly spaced sampled frames get a picture (0 = none)
    scale: int = 4                 # upscaling of the picture so labels are readable
    # categories to name masks with when the scene has no instance table (real scenes)
    categories: list[str] = field(default_factory=lambda: [
        "chair", "sofa", "bed", "table", "toilet", "tv", "plant", "sink", "cabinet",
        "refrigerator", "lamp", "picture", "counter", "shelf", "wall", "floor", "ceiling", "door",
    ])


@dataclass
class PerceptionConfig:
    # defaults = conf/perception/default.yaml (one source of truth, tests/foundation/test_config_defaults.py);
    # perception=sim: the ground-truth-fed sim + sim_vlm ablation, perception=real: sam + open_clip
    segmenter: str = "classical"   # sam | classical | sim
    encoder: str = "tinyvlm"       # open_clip | tinyvlm | sim_vlm
    frame_stride: int = 1      # perceive every k-th explore frame
    seed: int = 0
    device: str = "auto"       # auto | cpu | cuda (non-semantic)
    max_masks_per_frame: int = 255  # largest masks kept per frame (int16 label maps)
    sim: SimSegmenterConfig = field(default_factory=SimSegmenterConfig)
    classical: ClassicalSegmenterConfig = field(default_factory=ClassicalSegmenterConfig)
    sam: SamConfig = field(default_factory=SamConfig)
    open_clip: OpenClipConfig = field(default_factory=OpenClipConfig)
    sim_vlm: SimVLMConfig = field(default_factory=SimVLMConfig)
    tinyvlm: TinyVLMConfig = field(default_factory=TinyVLMConfig)
    preview: PreviewConfig = field(default_factory=PreviewConfig)


def coerce_config(cfg) -> PerceptionConfig:
    """A :class:`PerceptionConfig` from a dataclass, an OmegaConf node or a plain dict (unknown keys are errors)."""
    if isinstance(cfg, PerceptionConfig):
        return cfg
    from omegaconf import OmegaConf

    from pipeline.errors import UserError

    if cfg is None:
        return PerceptionConfig()
    try:
        node = OmegaConf.merge(OmegaConf.structured(PerceptionConfig), cfg)
        return OmegaConf.to_object(node)
    except Exception as e:  # omegaconf raises ConfigKeyError / ValidationError
        raise UserError(f"bad perception config: {e}; see pipeline/perception/config.py for the keys") from None


def validate_perception(cfg) -> None:
    """One-line UserError for perception values no backend can use (run before any stage)."""
    from pipeline.errors import UserError
    from pipeline.perception import ENCODERS, SEGMENTERS

    checks = [
        (cfg.segmenter in SEGMENTERS, f"perception.segmenter={cfg.segmenter!r}: use one of {', '.join(SEGMENTERS)}"),
        (cfg.encoder in ENCODERS, f"perception.encoder={cfg.encoder!r}: use one of {', '.join(ENCODERS)}"),
        (int(cfg.frame_stride) >= 1, f"perception.frame_stride={cfg.frame_stride} must be >= 1"),
        (1 <= int(cfg.max_masks_per_frame) <= 32767,
         f"perception.max_masks_per_frame={cfg.max_masks_per_frame} must be in 1..32767 (int16 label maps)"),
    ]
    for ok, msg in checks:
        if not ok:
            raise UserError(msg + " (set it in conf/perception/*.yaml or on the command line)")
