"""Inputs of the memory: frozen Gaussians and the views (camera, mask label map, mask rows).

Everything here is plain numpy/torch; :func:`load_inputs` reads the upstream
artifacts (explore, perceive, reconstruct) into these containers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from pipeline.camera import Intrinsics, check_rigid, invert_rigid
from pipeline.errors import UserError


@dataclass
class GaussianScene:
    """Frozen, activated Gaussians (geometry is never optimised by the memory)."""

    means: torch.Tensor     # [N, 3] float32, world (Habitat, y up), metres
    rgb: torch.Tensor       # [N, 3] float32, 0..1
    radius: torch.Tensor    # [N] float32, isotropic standard deviation, metres
    opacity: torch.Tensor   # [N] float32, 0..1

    @property
    def n(self) -> int:
        return int(self.means.shape[0])

    @classmethod
    def from_arrays(cls, means, rgb, log_radius, logit_opacity) -> "GaussianScene":
        """From the ``gaussians.zarr`` arrays (pre-activation radius and opacity)."""
        m = torch.as_tensor(np.asarray(means, dtype=np.float32))
        n = m.shape[0]
        c = torch.as_tensor(np.asarray(rgb, dtype=np.float32))
        lr = torch.as_tensor(np.asarray(log_radius, dtype=np.float32)).reshape(-1)
        lo = torch.as_tensor(np.asarray(logit_opacity, dtype=np.float32)).reshape(-1)
        if m.ndim != 2 or m.shape[1] != 3 or c.shape != (n, 3) or lr.shape != (n,) or lo.shape != (n,):
            raise UserError(f"gaussians: expected means [N,3], rgb [N,3], log_radius [N], logit_opacity [N], got "
                            f"{tuple(m.shape)}, {tuple(c.shape)}, {tuple(lr.shape)}, {tuple(lo.shape)}; rerun reconstruct")
        if n == 0:
            raise UserError("gaussians: the reconstruction has no Gaussians; check the reconstruct stage's frames_metrics")
        if not (torch.isfinite(m).all() and torch.isfinite(lr).all() and torch.isfinite(lo).all()):
            raise UserError("gaussians: NaN/inf in means, log_radius or logit_opacity; rerun reconstruct")
        return cls(m, c.clamp(0, 1), lr.exp(), torch.sigmoid(lo))


@dataclass
class View:
    """One training / association view at the memory's render resolution."""

    frame: int                  # explore frame index
    viewmat: torch.Tensor       # [4, 4] float32 world-to-camera (OpenCV RDF)
    intr: Intrinsics            # intrinsics at the render resolution
    labels: torch.Tensor        # [H, W] int64, local mask index 0..M-1, -1 = none
    rows: torch.Tensor          # [M] int64, row of each local mask in the global mask-feature table

    @property
    def n_masks(self) -> int:
        return int(self.rows.shape[0])


def resample_nearest(a: np.ndarray, h: int, w: int) -> np.ndarray:
    """Nearest-neighbour resampling of [..., H0, W0] buffers (labels, instance ids) to (h, w).

    Pixel centres follow :meth:`Intrinsics.scaled`: dst pixel u' sits at source coordinate
    (u' + 0.5) * W0 / w - 0.5 (rounded half to even).
    """
    h0, w0 = a.shape[-2:]
    if (h0, w0) == (h, w):
        return a
    u = np.clip(np.round((np.arange(w) + 0.5) * w0 / w - 0.5), 0, w0 - 1).astype(np.int64)
    v = np.clip(np.round((np.arange(h) + 0.5) * h0 / h - 0.5), 0, h0 - 1).astype(np.int64)
    return a[..., v[:, None], u[None, :]]


def resample_labels(labels: np.ndarray, src: Intrinsics, dst: Intrinsics) -> np.ndarray:
    """A label map [H, W] at ``src`` resolution resampled to ``dst`` (:func:`resample_nearest`)."""
    h, w = labels.shape
    if (h, w) != (src.height, src.width):
        raise UserError(f"label map is {w}x{h} but the explore intrinsics say {src.width}x{src.height}; rerun perceive")
    return resample_nearest(labels, dst.height, dst.width)


def make_view(frame: int, c2w: np.ndarray, intr: Intrinsics, labels: np.ndarray, mask_ids: np.ndarray,
              mask_rows: np.ndarray, min_pixels: int = 1) -> View:
    """Build a :class:`View` from a full-resolution-independent label map already at ``intr`` resolution.

    ``labels`` [H, W] holds the perceive stage's mask ids (-1 none); ``mask_ids`` / ``mask_rows``
    map the ids of this frame to rows of the mask table. Ids absent from the table and masks with
    fewer than ``min_pixels`` pixels become -1; the others are renumbered 0..M-1.
    """
    lab = np.asarray(labels).astype(np.int64)
    lut_size = int(max(lab.max(initial=-1), np.max(mask_ids, initial=-1))) + 2
    lut_row = np.full(lut_size, -1, dtype=np.int64)
    ids = np.asarray(mask_ids, dtype=np.int64)
    keep = ids >= 0
    lut_row[ids[keep]] = np.asarray(mask_rows, dtype=np.int64)[keep]
    row_map = lut_row[np.where(lab >= 0, lab, lut_size - 1)]      # [H, W] table row, -1 none
    rows, inv, counts = np.unique(row_map, return_inverse=True, return_counts=True)
    inv = inv.reshape(lab.shape)
    good = (rows >= 0) & (counts >= min_pixels)
    new_index = np.full(len(rows), -1, dtype=np.int64)
    new_index[good] = np.arange(int(good.sum()))
    local = new_index[inv]
    w2c = invert_rigid(np.asarray(c2w, dtype=np.float64)).astype(np.float32)
    return View(int(frame), torch.from_numpy(w2c), intr, torch.from_numpy(local), torch.from_numpy(rows[good]))


def select_frames(frames: np.ndarray, stride: int, max_views: int) -> np.ndarray:
    """Positions (into ``frames``) of every ``stride``-th frame, then at most ``max_views`` evenly spaced."""
    if stride < 1:
        raise UserError(f"memory.views.frame_stride must be >= 1, got {stride}")
    pos = np.arange(0, len(frames), stride)
    if max_views and len(pos) > max_views:
        pos = pos[np.round(np.linspace(0, len(pos) - 1, max_views)).astype(np.int64)]
    return pos


@dataclass
class MemoryInputs:
    gaussians: GaussianScene
    views: list[View]             # training views (feature learning, codebook)
    mask_features: torch.Tensor   # [R, D] float32, L2-normalised vision-language features
    keyframes: bool
    #: views the 2D-3D association reads (default: the training views). Association is one
    #: forward pass per view, so it can afford every perceived frame where training cannot.
    assoc_views: list[View] | None = None

    @property
    def association_views(self) -> list[View]:
        return self.views if self.assoc_views is None else self.assoc_views


def load_inputs(reconstruct, perceive, explore, views_cfg, assoc_cfg=None) -> MemoryInputs:
    """Read the upstream artifacts into :class:`MemoryInputs` (views at the memory resolution).

    Training views: every ``views_cfg.frame_stride``-th perceived frame, at most ``max_views``.
    Association views (``assoc_cfg`` given): every ``assoc_cfg.frame_stride``-th perceived frame,
    at most ``assoc_cfg.max_views`` (0 = all); where a frame is in both, the two lists hold the same
    :class:`View` object, so a :class:`~pipeline.memory.render.WeightCache` of the training views serves it.
    """
    g = reconstruct.zarr("gaussians")
    gs = GaussianScene.from_arrays(g["means"][:], g["rgb"][:], g["log_radius"][:], g["logit_opacity"][:])

    table = perceive.table("masks")
    for col in ("frame", "mask_id", "feature"):
        if col not in table.columns:
            raise UserError(f"perceive masks.parquet has no column {col!r}; rerun perceive")
    if len(table) == 0:
        raise UserError("perceive masks.parquet has no masks; check the perceive stage (segmenter settings)")
    feats = np.stack(table["feature"].to_numpy()).astype(np.float32)       # [R, D]
    norms = np.linalg.norm(feats, axis=1, keepdims=True)
    if not np.isfinite(feats).all():
        raise UserError("perceive masks.parquet has NaN/inf features; rerun perceive")
    feats = feats / np.maximum(norms, 1e-12)

    mz = perceive.zarr("masks")
    mframes = np.asarray(mz["frames"][:], dtype=np.int64)
    labels_arr = mz["labels"]

    traj = explore.table("trajectory")
    intr_full = Intrinsics.from_dict(explore.attrs["intrinsics"])
    intr = intr_full.scaled(views_cfg.resolution_scale) if views_cfg.resolution_scale != 1.0 else intr_full
    c2w_all = {int(f): np.asarray(c, dtype=np.float64).reshape(4, 4) for f, c in zip(traj["frame"], traj["c2w"])}

    by_frame = {int(f): grp for f, grp in table.groupby("frame")}
    built: dict[int, View | None] = {}

    def view_at(p: int) -> View | None:
        if p not in built:
            f = int(mframes[p])
            if f not in c2w_all:
                raise UserError(f"perceive frame {f} has no pose in the explore trajectory; perceive and explore artifacts disagree")
            c2w = c2w_all[f]
            check_rigid(c2w, where=f"explore frame {f}")
            grp = by_frame.get(f)
            v = None                                               # a frame without masks teaches nothing
            if grp is not None:
                lab = resample_labels(np.asarray(labels_arr[int(p)]), intr_full, intr)
                v = make_view(f, c2w, intr, lab, grp["mask_id"].to_numpy(), grp.index.to_numpy(),
                              views_cfg.min_mask_pixels)
                v = v if v.n_masks else None
            built[p] = v
        return built[p]

    def views_of(stride: int, max_views: int) -> list[View]:
        return [v for p in select_frames(mframes, stride, max_views) if (v := view_at(int(p))) is not None]

    views = views_of(views_cfg.frame_stride, views_cfg.max_views)
    if not views:
        raise UserError("memory: none of the selected views has a usable mask; lower memory.views.min_mask_pixels "
                        "or memory.views.frame_stride")
    assoc_views = views_of(assoc_cfg.frame_stride, assoc_cfg.max_views) if assoc_cfg is not None else None
    return MemoryInputs(gs, views, torch.from_numpy(feats), bool(reconstruct.attrs.get("keyframes", True)),
                        assoc_views)
