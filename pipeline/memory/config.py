"""Config schema of the language memory (feature learning, codebook, association) and of its query
(:class:`QueryConfig`, which lives in ``localize.lagmemo``: querying never rebuilds the memory).

Every number the memory stage uses lives here. The defaults are the CPU
profile (2 cores, ~5 minutes on the demo house); the paper's GPU values are
given in the comments and in ``docs/memory.md``.
"""

from dataclasses import dataclass, field
from typing import List


@dataclass
class ViewsConfig:
    """Which recorded views the memory trains and associates on, and at what resolution."""

    frame_stride: int = 2            # every k-th perceived frame (GPU: 1)
    max_views: int = 120             # cap after striding, evenly spaced (GPU: 0 = no cap)
    resolution_scale: float = 1.0    # relative to the explore frames (demo: 160x120 already)
    min_mask_pixels: int = 6         # masks smaller than this at the render resolution are ignored
    min_weight: float = 0.005        # cached compositing weights below this are dropped (memory bound)


@dataclass
class FeatureConfig:
    """Instance-feature learning (OpenGaussian-style), geometry frozen."""

    iters: int = 1500                # optimisation steps, one view each (GPU: 10 000)
    lr: float = 0.03                 # Adam on the raw per-Gaussian features
    init_scale: float = 0.1          # raw features start as init_scale x N(0, 1) (small: fast angular moves)
    min_silhouette: float = 0.5      # pixels with rendered alpha below this are ignored
    cohesion_weight: float = 1.0     # pixels close to their mask mean
    separation_weight: float = 1.0   # mask means far apart
    separation_eps: float = 0.1      # 1 / (|mu_a - mu_b|^2 + eps): bounded when means coincide
    separation_rank_decay: float = 0.5  # pair of rank r (closest = 0) weighted decay^(r / n_masks)
    max_pixels_per_mask: int = 256   # random pixel subsample per mask and step (0 = all)


@dataclass
class CodebookConfig:
    """Two-level codebook: coarse over [feature, position], fine over feature; straight-through training."""

    k1: int = 96                     # coarse clusters (paper: 32; see docs/memory.md, codebook size)
    k2: int = 10                     # fine clusters per coarse cluster (paper: 5)
    # fixed: k1 x k2 as above. auto: sized from the scene itself, no score involved
    # (pipeline.memory.codebook.auto_size): k1 = ground-plane area covered by the Gaussians /
    # area_per_coarse_m2, k2 = mean masks per training view x fine_per_mask, each clipped to its range.
    sizing: str = "auto"
    area_per_coarse_m2: float = 2.0  # ~ the demo house's 96 coarse cells over ~200 m^2 (dev house 0)
    area_cell_m: float = 0.5         # ground-plane cell for measuring the covered area
    fine_per_mask: float = 1.0       # fine entries per mask seen in a typical view
    k1_range: List[int] = field(default_factory=lambda: [16, 256])
    k2_range: List[int] = field(default_factory=lambda: [3, 16])
    pos_weight: float = 1.0          # position (metres) x pos_weight joins the feature in the coarse k-means
    kmeans_iters: int = 30           # Lloyd iterations per k-means
    st_iters: int = 80               # straight-through steps per level (GPU: 5 000)
    lr: float = 0.005                # Adam on raw features and centres during the straight-through steps
    reassign_every: int = 20         # re-assign Gaussians to their nearest centre every k steps
    min_opacity: float = 0.0         # Gaussians below this opacity get entry -1
    min_seen_weight: float = 0.05    # ... and so do Gaussians whose total weight over the views is below this


@dataclass
class AssociationConfig:
    """2D-3D association of codebook entries with the masks' vision-language features."""

    # Views read by the association, chosen among *all* perceived frames (not only the training
    # views): one forward pass per view, so objects seen in few frames still get their masks.
    frame_stride: int = 1            # every k-th perceived frame
    max_views: int = 0               # cap after striding, evenly spaced (0 = no cap)
    entry_silhouette: float = 0.3    # pixel belongs to an entry where its rendered weight exceeds this
    threshold: float = 0.2           # accept (entry, mask) when IoU x (1 - L1) is above this
    distance: str = "l1_mean"        # l1_mean (mean |a - b| over the d dims) | l1 (sum over d)
    min_occupancy: int = 2           # drop entries matched in fewer views
    one_mask_per_entry: bool = True  # per view an entry takes only its best mask
    weighting: str = "mean"          # mean (paper) | score (weighted by the match score)


@dataclass
class AutoencoderQueryConfig:
    """Query rule of the autoencoder ablation's index (how Gaussian scores become top-k locations)."""

    query_grid: int = 16             # latents binned on a grid of this many cells per axis, one decode per
    #                                  occupied cell at query time (0 = decode every Gaussian)
    top_fraction: float = 0.02       # highest-scoring fraction of the Gaussians clustered into candidates
    cluster_cell_m: float = 0.5      # ground-plane cell of the candidate clustering
    min_cluster_gaussians: int = 5


@dataclass
class QueryConfig:
    """Goal look-up against the memory: ``localize.lagmemo`` (querying only; not part of the memory's key).

    Entry locations are computed at query time from the memory's per-Gaussian entries, means and
    opacities (``features.zarr``), so a sweep over these settings reuses the memory artifact.
    """

    min_opacity: float = 0.1         # Gaussians that define an entry's location
    # Distinct locations: skip an entry whose location is within this ground-plane distance (m) of
    # an already chosen one. 0 = the paper's rule (plain top-k entries).
    nms_radius: float = 1.0
    location: str = "mean"           # mean (paper) | mode (densest 0.5 m cell of the entry, then mean around it)
    mode_cell_m: float = 0.5
    autoencoder: AutoencoderQueryConfig = field(default_factory=AutoencoderQueryConfig)


@dataclass
class AutoencoderConfig:
    """The ablation ``memory.quantizer=autoencoder`` (LangSplat-style 3-d latent)."""

    latent: int = 3
    hidden: List[int] = field(default_factory=lambda: [128, 64])  # encoder widths; the decoder mirrors them
    ae_iters: int = 1500             # autoencoder steps on the scene's mask features
    ae_lr: float = 0.003
    render_iters: int = 300          # latent-splatting steps, one view each
    render_lr: float = 0.01
    # its query settings (grid, candidate clustering): localize.lagmemo.autoencoder


@dataclass
class MemoryConfig:
    quantizer: str = "codebook"   # codebook | autoencoder
    dim: int = 6                  # per-Gaussian instance feature dimension (paper: 6)
    views: ViewsConfig = field(default_factory=ViewsConfig)
    features: FeatureConfig = field(default_factory=FeatureConfig)
    codebook: CodebookConfig = field(default_factory=CodebookConfig)
    association: AssociationConfig = field(default_factory=AssociationConfig)
    autoencoder: AutoencoderConfig = field(default_factory=AutoencoderConfig)
    render_backend: str = "auto"  # rasteriser backend (pipeline.splat): auto | numba | numba32 | torch | dense | gsplat
    label: str = ""               # method-name suffix in the scores (``lagmemo-<label>``), for ablation variants
    seed: int = 0
    device: str = "auto"
