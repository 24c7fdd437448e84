"""SplaTAM-style Gaussian mapping with known poses and PSNR-weighted keyframe retrieval.

Per mapped frame (every ``frame_stride``-th frame of the recording, rendered at
``resolution_scale`` x the recorded resolution):

1. **Densify**: render the current map from the frame's pose; add one Gaussian
   per candidate pixel with valid observed depth where the silhouette is below
   ``densify_alpha`` or the rendered depth is behind the observed depth by more
   than ``densify_depth_factor`` x the median depth error. The candidate pixels
   lie on a grid of step ``densify_pixel_stride`` whose offset cycles from frame
   to frame (step 1 = every pixel, the paper). A new Gaussian sits at the
   back-projected pixel centre with the observed colour, opacity
   ``init_opacity`` and radius ``depth / mean focal x stride`` (the footprint
   of one grid cell at the render resolution).
2. **Optimise** ``L = w_color (w_l1 L1(C) + (1 - w_l1)(1 - SSIM(C))) + w_depth L1(D)``
   (depth L1 over pixels with valid depth and rendered silhouette above
   ``depth_loss_alpha_min``; rendered depth is alpha-weighted, un-normalised; colour terms
   and PSNR over valid-depth pixels when ``mask_invalid_depth``)
   with Adam and SplaTAM's per-parameter learning rates; a fresh optimiser per
   frame (as SplaTAM). ``iters_current`` (p1) iterations on the current frame,
   then ``iters_keyframes`` (p2) iterations, each on one past mapped frame
   drawn with probability proportional to ``(1 / PSNR)^keyframe_power``.
   The PSNR table holds, per mapped frame, the PSNR of its latest render: it is
   set after the frame is mapped, updated whenever a frame is rendered for an
   optimisation step, and fully refreshed (every mapped frame re-rendered)
   every ``psnr_refresh_every`` mapped frames. Before any past frame exists
   (the first mapped frame) the p2 iterations go to the current frame.
   With ``keyframes=false`` there is no replay: the p2 iterations go to the
   current frame (``no_keyframes_iters="current"``, same budget) or are
   skipped (``"none"``).
3. **Prune** Gaussians with opacity < ``prune_opacity`` or radius >
   ``prune_radius_factor`` x scene radius (scene radius = largest valid depth
   over the mapped frames / ``scene_radius_depth_ratio``, SplaTAM's rule).

After mapping, :func:`evaluate` renders **every** frame of the recording (not
only mapped ones) for the final PSNR / depth-L1 table.

A NaN or inf loss or parameter raises :class:`pipeline.errors.StageFailed`
naming the frame; frames without valid depth are skipped and counted; poses
that are not rigid raise :class:`pipeline.errors.UserError`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from pipeline.camera import Intrinsics, backproject, check_rigid
from pipeline.errors import StageFailed, UserError
from pipeline.splat.config import ReconConfig
from pipeline.splat.gaussians import Gaussians, LearningRates
from pipeline.splat.losses import l1, psnr, ssim, ssim_map

RenderFn = Callable[..., object]


# ----------------------------------------------------------------------------------------
# frame preparation
# ----------------------------------------------------------------------------------------


def _bins(n_in: int, n_out: int) -> np.ndarray:
    """Start index (into ``n_in`` high-res pixels) of each of ``n_out`` low-res bins (pixel-centre rule)."""
    # high-res pixel i goes to low-res bin floor((i + 0.5) * n_out / n_in)
    owner = np.floor((np.arange(n_in) + 0.5) * n_out / n_in).astype(np.int64)
    starts = np.searchsorted(owner, np.arange(n_out), side="left")
    return starts


def downsample_depth(depth: np.ndarray, width: int, height: int, mode: str = "min") -> np.ndarray:
    """Depth ``[H, W]`` (metres, 0 = invalid) -> ``[height, width]`` without mixing surfaces.

    ``min``: each low-res pixel takes the nearest valid depth among the high-res
    pixels whose centres fall in it (a foreground edge wins; invalid only if all
    are invalid). ``nearest``: the high-res pixel closest to the low-res centre.
    Upsampling always uses nearest.
    """
    depth = np.asarray(depth, dtype=np.float32)
    h, w = depth.shape
    if (h, w) == (height, width):
        return np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
    if mode == "min" and height <= h and width <= w:
        d = np.where(np.isfinite(depth) & (depth > 0), depth, np.inf)
        d = np.minimum.reduceat(d, _bins(h, height), axis=0)
        d = np.minimum.reduceat(d, _bins(w, width), axis=1)
        return np.where(np.isfinite(d), d, 0.0).astype(np.float32)
    if mode not in ("min", "nearest"):
        raise UserError(f"recon.depth_downsample={mode!r} is not known; use 'min' or 'nearest'")
    rows = np.clip(np.round((np.arange(height) + 0.5) * h / height - 0.5).astype(np.int64), 0, h - 1)
    cols = np.clip(np.round((np.arange(width) + 0.5) * w / width - 0.5).astype(np.int64), 0, w - 1)
    out = depth[rows][:, cols]
    return np.where(np.isfinite(out) & (out > 0), out, 0.0).astype(np.float32)


def downsample_rgb(rgb: np.ndarray, width: int, height: int) -> np.ndarray:
    """Colour ``[H, W, 3]`` uint8 -> ``[height, width, 3]`` uint8 (area averaging; linear when upsampling)."""
    import cv2

    rgb = np.ascontiguousarray(rgb)
    if rgb.shape[:2] == (height, width):
        return rgb.copy()
    interp = cv2.INTER_AREA if height <= rgb.shape[0] else cv2.INTER_LINEAR
    return cv2.resize(rgb, (width, height), interpolation=interp)


@dataclass
class Frames:
    """The recording at the render resolution.

    ``rgb`` [F, H, W, 3] uint8, ``depth`` [F, H, W] float32 metres (0 = invalid),
    ``c2w`` [F, 4, 4] float64 OpenCV RDF camera-to-world, ``intr`` render intrinsics,
    ``frame_ids`` [F] the recording's frame numbers.
    """

    rgb: np.ndarray
    depth: np.ndarray
    c2w: np.ndarray
    intr: Intrinsics
    frame_ids: np.ndarray

    def __len__(self) -> int:
        return int(self.rgb.shape[0])


def prepare_frames(
    rgb, depth, c2w: np.ndarray, intr: Intrinsics, cfg: ReconConfig, frame_ids=None, progress: bool = False
) -> Frames:
    """Validate and resample the recording (rgb [F,H,W,3] u8, depth [F,H,W] m, c2w [F,4,4]).

    ``rgb`` and ``depth`` may be lazily indexed arrays (zarr); they are read one frame at a time.
    """
    n = int(rgb.shape[0])
    c2w = np.asarray(c2w, dtype=np.float64)
    if c2w.shape != (n, 4, 4):
        raise UserError(f"reconstruct: {n} frames but poses of shape {c2w.shape}; the explore trajectory must have one 4x4 c2w per frame")
    if tuple(depth.shape) != (n, intr.height, intr.width) or tuple(rgb.shape) != (n, intr.height, intr.width, 3):
        raise UserError(
            f"reconstruct: frames rgb {tuple(rgb.shape)} / depth {tuple(depth.shape)} do not match the intrinsics "
            f"{intr.width}x{intr.height}; re-run the explore stage"
        )
    check_rigid(c2w, where="reconstruct: trajectory frame")
    if cfg.resolution_scale <= 0:
        raise UserError(f"recon.resolution_scale={cfg.resolution_scale} must be > 0")
    rintr = intr.scaled(cfg.resolution_scale)
    rgb_out = np.empty((n, rintr.height, rintr.width, 3), np.uint8)
    depth_out = np.empty((n, rintr.height, rintr.width), np.float32)
    for i in tqdm(range(n), desc="reconstruct: load frames", disable=not progress, leave=False):
        rgb_out[i] = downsample_rgb(np.asarray(rgb[i]), rintr.width, rintr.height)
        depth_out[i] = downsample_depth(np.asarray(depth[i], dtype=np.float32), rintr.width, rintr.height, cfg.depth_downsample)
    ids = np.arange(n) if frame_ids is None else np.asarray(frame_ids)
    return Frames(rgb_out, depth_out, c2w, rintr, ids)


# ----------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------


def keyframe_probabilities(psnr_db: np.ndarray, power: float = 4.0, floor_db: float = 1.0) -> np.ndarray:
    """Sampling probabilities ``p_i ∝ (1 / max(PSNR_i, floor))^power`` (sum 1)."""
    x = np.maximum(np.asarray(psnr_db, dtype=np.float64), floor_db)
    # normalise by the smallest PSNR first: the weights then lie in (0, 1], no under/overflow
    w = (x.min() / x) ** power
    return w / w.sum()


def scene_radius(depth: np.ndarray, ratio: float) -> float:
    """SplaTAM's scene radius: largest valid depth (m) / ``ratio``."""
    d = np.asarray(depth)
    valid = d[np.isfinite(d) & (d > 0)]
    return float(valid.max() / ratio) if valid.size else 0.0


def prune_radius(cfg: ReconConfig, radius_of_scene: float, intr: Intrinsics) -> float:
    """Radius (m) above which Gaussians are pruned.

    SplaTAM's ``prune_radius_factor x scene radius``, raised to ``prune_radius_init_factor`` x the
    largest radius a new Gaussian can get (``max depth / mean focal x densify stride``) so that at
    low render resolutions freshly added far Gaussians are not removed at once.
    """
    mean_f = 0.5 * (intr.fx + intr.fy)
    max_depth = radius_of_scene * cfg.scene_radius_depth_ratio
    largest_new = max_depth / mean_f * cfg.densify_pixel_stride * cfg.init_radius_scale
    return max(cfg.prune_radius_factor * radius_of_scene, cfg.prune_radius_init_factor * largest_new)


def resolve_device(device: str) -> torch.device:
    if device in ("auto", None):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def _default_render() -> RenderFn:
    from pipeline.splat import render

    return render


def make_camera(c2w: np.ndarray, intr: Intrinsics, device: torch.device):
    """``pipeline.splat.Camera`` (world-to-camera RDF) of an RDF camera-to-world pose [4, 4]."""
    from pipeline.splat import Camera

    return Camera.from_c2w(np.asarray(c2w, dtype=np.float64), intr, device=device)


def validate_config(cfg: ReconConfig) -> None:
    """Raise :class:`UserError` for values the mapper cannot use."""
    checks = [
        (cfg.frame_stride >= 1, f"recon.frame_stride={cfg.frame_stride} must be >= 1"),
        (cfg.resolution_scale > 0, f"recon.resolution_scale={cfg.resolution_scale} must be > 0"),
        (cfg.iters_current >= 0 and cfg.iters_keyframes >= 0, "recon.iters_current / iters_keyframes must be >= 0"),
        (cfg.densify_pixel_stride >= 1, f"recon.densify_pixel_stride={cfg.densify_pixel_stride} must be >= 1"),
        (cfg.no_keyframes_iters in ("current", "none"), f"recon.no_keyframes_iters={cfg.no_keyframes_iters!r}: use 'current' or 'none'"),
        (cfg.depth_downsample in ("min", "nearest"), f"recon.depth_downsample={cfg.depth_downsample!r}: use 'min' or 'nearest'"),
        (0.0 < cfg.init_opacity < 1.0, f"recon.init_opacity={cfg.init_opacity} must be in (0, 1)"),
        (cfg.psnr_refresh_every >= 1, f"recon.psnr_refresh_every={cfg.psnr_refresh_every} must be >= 1"),
        (cfg.ssim_window % 2 == 1, f"recon.ssim_window={cfg.ssim_window} must be odd"),
    ]
    for ok, msg in checks:
        if not ok:
            raise UserError(msg + " (set it in conf/recon/*.yaml or on the command line)")


# ----------------------------------------------------------------------------------------
# the mapper
# ----------------------------------------------------------------------------------------


@dataclass
class FrameResult:
    frame: int
    psnr: float
    depth_l1: float
    n_gaussians: int
    seconds: float
    n_added: int = 0
    n_pruned: int = 0


class Mapper:
    """Incremental mapper over a :class:`Frames` recording (see the module docstring).

    ``render_fn`` defaults to :func:`pipeline.splat.render`; tests may pass another
    function with the same signature.
    """

    def __init__(
        self,
        cfg: ReconConfig,
        frames: Frames,
        radius_of_scene: float | None = None,
        render_fn: RenderFn | None = None,
        device: torch.device | str | None = None,
    ):
        validate_config(cfg)
        self.cfg = cfg
        self.frames = frames
        self.device = resolve_device(cfg.device) if device is None else torch.device(device)
        self.render_fn = render_fn or _default_render()
        self.gaussians = Gaussians.empty(self.device)
        self.lr = LearningRates.from_config(cfg)
        self.rng = np.random.default_rng(cfg.seed)
        self.scene_radius = radius_of_scene if radius_of_scene is not None else scene_radius(frames.depth, cfg.scene_radius_depth_ratio)
        self.max_radius = prune_radius(cfg, self.scene_radius, frames.intr)
        self.mapped: list[int] = []                 # frame positions (into `frames`) mapped so far
        self.psnr_table: dict[int, float] = {}       # frame position -> PSNR (dB) of its latest render
        self.skipped_no_depth: list[int] = []        # frame ids skipped for lack of valid depth
        self._cache: dict[int, tuple] = {}
        self._current: int | None = None

    # --- data ---------------------------------------------------------------------
    def _frame(self, i: int, cache: bool = True):
        """(rgb [H,W,3] f32 0..1, depth [H,W] f32, camera) of frame position ``i`` on the device.

        Mapped frames are kept on the device (they are replayed); others (``cache=False``) are not.
        """
        if i in self._cache:
            return self._cache[i]
        rgb = torch.as_tensor(self.frames.rgb[i], device=self.device).float() / 255.0
        depth = torch.as_tensor(self.frames.depth[i], device=self.device).float()
        cam = make_camera(self.frames.c2w[i], self.frames.intr, self.device)
        if cache:
            self._cache[i] = (rgb, depth, cam)
        return rgb, depth, cam

    def render(self, i: int, cache: bool = True):
        """Render the current map from frame position ``i`` (differentiable)."""
        _, _, cam = self._frame(i, cache)
        g = self.gaussians
        return self.render_fn(g.means, g.rgb, g.radius, g.opacity, cam, backend=self.cfg.backend)

    def _empty_render(self):
        h, w = self.frames.intr.height, self.frames.intr.width
        z = torch.zeros((h, w), device=self.device)
        return torch.zeros((h, w, 3), device=self.device), z, z

    @torch.no_grad()
    def _render_eval(self, i: int, cache: bool = True):
        if len(self.gaussians) == 0:
            return self._empty_render()
        out = self.render(i, cache)
        return out.color, out.depth, out.alpha

    # --- densification --------------------------------------------------------------
    @torch.no_grad()
    def densify_mask(self, i: int, grid_phase: int = 0) -> torch.Tensor:
        """``[H, W]`` bool: pixels of frame position ``i`` that get a new Gaussian."""
        cfg = self.cfg
        _, depth, _ = self._frame(i)
        _, r_depth, r_alpha = self._render_eval(i)
        valid = depth > 0
        need = r_alpha < cfg.densify_alpha
        if valid.any():
            err = (r_depth - depth).abs()
            med = err[valid].median()
            need |= (r_depth > depth) & (err > cfg.densify_depth_factor * med)
        mask = valid & need
        s = cfg.densify_pixel_stride
        if s > 1:
            k = grid_phase % (s * s)
            grid = torch.zeros_like(mask)
            grid[k // s :: s, k % s :: s] = True
            mask &= grid
        return mask

    @torch.no_grad()
    def densify(self, i: int, grid_phase: int = 0) -> int:
        """Add Gaussians for frame position ``i``; returns how many were added."""
        cfg = self.cfg
        mask = self.densify_mask(i, grid_phase)
        n = int(mask.sum())
        if n == 0:
            return 0
        rgb, depth, _ = self._frame(i)
        intr = self.frames.intr
        m = mask.cpu().numpy()
        pts = backproject(self.frames.depth[i], intr, self.frames.c2w[i])[m]  # [M, 3] float64 world
        d = depth[mask]                                                         # [M]
        mean_f = 0.5 * (intr.fx + intr.fy)
        radius = d / mean_f * cfg.densify_pixel_stride * cfg.init_radius_scale
        self.gaussians.add(
            torch.as_tensor(pts, dtype=torch.float32, device=self.device),
            rgb[mask],
            radius,
            torch.full((n,), cfg.init_opacity, device=self.device),
        )
        return n

    # --- optimisation -------------------------------------------------------------------
    def loss(self, out, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """Mapping loss of one render against the observed colour [H,W,3] and depth [H,W]."""
        cfg = self.cfg
        valid = depth > 0
        color, obs = out.color, rgb
        if cfg.mask_invalid_depth:
            m = valid[..., None].to(color.dtype)
            color, obs = color * m, obs * m          # invalid pixels: 0 in both (no gradient)
            l_l1 = l1(color, obs, valid)
            s = ssim_map(color, obs, cfg.ssim_window, cfg.ssim_sigma)
            l_ssim = 1.0 - (s[valid].mean() if bool(valid.any()) else s.mean())
        else:
            l_l1 = l1(color, obs)
            l_ssim = 1.0 - ssim(color, obs, cfg.ssim_window, cfg.ssim_sigma)
        l_color = cfg.w_l1 * l_l1 + (1.0 - cfg.w_l1) * l_ssim
        mask = valid & (out.alpha.detach() > cfg.depth_loss_alpha_min)
        l_depth = l1(out.depth, depth, mask)
        return cfg.w_color * l_color + cfg.w_depth * l_depth

    def psnr_of(self, color: torch.Tensor, rgb: torch.Tensor, depth: torch.Tensor) -> float:
        """PSNR (dB) of a render, over valid-depth pixels when ``mask_invalid_depth`` (NaN if none)."""
        return float(psnr(color, rgb, depth > 0 if self.cfg.mask_invalid_depth else None))

    def _step(self, opt: torch.optim.Optimizer, i: int, it: int) -> float:
        rgb, depth, _ = self._frame(i)
        out = self.render(i)
        loss = self.loss(out, rgb, depth)
        frame_id = int(self.frames.frame_ids[self._current if self._current is not None else i])
        if not torch.isfinite(loss):
            raise StageFailed(
                f"reconstruct: loss is {float(loss.detach())} while mapping frame {frame_id} (iteration {it}, "
                f"rendering frame {int(self.frames.frame_ids[i])}); lower the recon learning rates or check that frame's depth and pose"
            )
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        self.gaussians.clamp_()
        if not self.gaussians.all_finite():
            raise StageFailed(
                f"reconstruct: Gaussian parameters became NaN/inf while mapping frame {frame_id} (iteration {it}); "
                "lower the recon learning rates or check that frame's depth and pose"
            )
        if i in self.psnr_table:
            with torch.no_grad():
                p = self.psnr_of(out.color.detach(), rgb, depth)
            if np.isfinite(p):
                self.psnr_table[i] = p
        return float(loss.detach())

    def sample_keyframes(self, n: int) -> list[int]:
        """Draw ``n`` past mapped frame positions with probability ∝ (1/PSNR)^power."""
        past = [j for j in self.mapped if j in self.psnr_table]
        if not past or n == 0:
            return []
        p = keyframe_probabilities(np.array([self.psnr_table[j] for j in past]), self.cfg.keyframe_power, self.cfg.psnr_floor_db)
        return [past[k] for k in self.rng.choice(len(past), size=n, p=p)]

    @torch.no_grad()
    def refresh_psnr_table(self) -> None:
        """Re-render every mapped frame and store its PSNR."""
        for j in self.mapped:
            color, _, _ = self._render_eval(j)
            rgb, depth, _ = self._frame(j)
            self.psnr_table[j] = self.psnr_of(color, rgb, depth)

    @torch.no_grad()
    def frame_metrics(self, i: int, cache: bool = True, images: bool = False):
        """(PSNR dB, depth L1 m over valid observed pixels) of frame position ``i``.

        PSNR is over valid-depth pixels when ``mask_invalid_depth`` (NaN for a frame without
        valid depth), else over the whole image; depth L1 is NaN without valid depth.

        With ``images=True`` also the rendered (colour [H,W,3], depth [H,W]).
        """
        rgb, depth, _ = self._frame(i, cache)
        color, r_depth, _ = self._render_eval(i, cache)
        valid = depth > 0
        d_l1 = float((r_depth - depth).abs()[valid].mean()) if valid.any() else float("nan")
        p = self.psnr_of(color, rgb, depth)
        if images:
            return p, d_l1, (color, r_depth)
        return p, d_l1

    def map_frame(self, i: int) -> FrameResult | None:
        """Densify, optimise and prune for frame position ``i``; ``None`` if it has no valid depth."""
        cfg = self.cfg
        t0 = time.perf_counter()
        frame_id = int(self.frames.frame_ids[i])
        if not (self.frames.depth[i] > 0).any():
            self.skipped_no_depth.append(frame_id)
            return None
        self._current = i
        n_added = self.densify(i, grid_phase=len(self.mapped))
        if len(self.gaussians) > 0:
            opt = self.gaussians.optimizer(self.lr)
            it = 0
            for _ in range(cfg.iters_current):
                self._step(opt, i, it)
                it += 1
            if cfg.keyframes:
                targets = self.sample_keyframes(cfg.iters_keyframes)
                if not targets:  # first mapped frame: nothing to replay yet
                    targets = [i] * cfg.iters_keyframes
            else:
                targets = [i] * cfg.iters_keyframes if cfg.no_keyframes_iters == "current" else []
            for j in targets:
                self._step(opt, j, it)
                it += 1
        n_pruned = self.gaussians.prune(cfg.prune_opacity, self.max_radius) if self.max_radius > 0 else 0
        self.mapped.append(i)
        p, d_l1 = self.frame_metrics(i)
        self.psnr_table[i] = p
        if cfg.keyframes and len(self.mapped) % cfg.psnr_refresh_every == 0:
            self.refresh_psnr_table()
        self._current = None
        return FrameResult(frame_id, p, d_l1, len(self.gaussians), time.perf_counter() - t0, n_added, n_pruned)


# ----------------------------------------------------------------------------------------
# whole recording
# ----------------------------------------------------------------------------------------


@dataclass
class ReconResult:
    gaussians: Gaussians
    metrics: pd.DataFrame          # frame, psnr, depth_l1, n_gaussians, seconds, kind
    comparisons: dict[int, np.ndarray] = field(default_factory=dict)  # frame id -> [2H, 2W, 3] u8
    summary: dict = field(default_factory=dict)


def mapped_positions(n_frames: int, stride: int) -> list[int]:
    """Positions of the frames that are mapped: 0, stride, 2 stride, ..."""
    return list(range(0, n_frames, stride))


def comparison_image(rgb_obs, rgb_ren, depth_obs, depth_ren, depth_max: float) -> np.ndarray:
    """``[2H, 2W, 3]`` uint8: observed | rendered colour on top, observed | rendered depth below (turbo)."""
    import cv2

    def col(d):
        x = np.clip(np.nan_to_num(d) / max(depth_max, 1e-6), 0, 1)
        img = cv2.applyColorMap((x * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
        img[np.asarray(d) <= 0] = 0
        return img

    top = np.concatenate([rgb_obs, rgb_ren], axis=1)
    bottom = np.concatenate([col(depth_obs), col(depth_ren)], axis=1)
    return np.ascontiguousarray(np.concatenate([top, bottom], axis=0))


@torch.no_grad()
def evaluate(mapper: Mapper, progress: bool = False, n_comparisons: int = 0) -> tuple[list[dict], dict[int, np.ndarray]]:
    """Render every frame of the recording; rows of kind 'eval' and comparison images of a few frames."""
    frames = mapper.frames
    n = len(frames)
    show = set(np.linspace(0, n - 1, n_comparisons).round().astype(int).tolist()) if n_comparisons > 0 and n else set()
    depth_max = float(frames.depth.max()) if frames.depth.size else 1.0
    rows, comps = [], {}
    for i in tqdm(range(n), desc="reconstruct: evaluate", disable=not progress, leave=False):
        t0 = time.perf_counter()
        p, d_l1, (color, r_depth) = mapper.frame_metrics(i, cache=False, images=True)
        rows.append(dict(frame=int(frames.frame_ids[i]), psnr=p, depth_l1=d_l1, n_gaussians=len(mapper.gaussians),
                         seconds=time.perf_counter() - t0, kind="eval"))
        if i in show:
            ren = (color.clamp(0, 1).cpu().numpy() * 255 + 0.5).astype(np.uint8)
            comps[int(frames.frame_ids[i])] = comparison_image(frames.rgb[i], ren, frames.depth[i], r_depth.cpu().numpy(), depth_max)
    return rows, comps


def reconstruct(
    frames: Frames, cfg: ReconConfig, progress: bool = False, render_fn: RenderFn | None = None,
    device: torch.device | str | None = None,
) -> ReconResult:
    """Map the frames (every ``frame_stride``-th), then evaluate on all of them."""
    validate_config(cfg)
    torch.manual_seed(cfg.seed)
    positions = mapped_positions(len(frames), cfg.frame_stride)
    radius = scene_radius(frames.depth[positions], cfg.scene_radius_depth_ratio)
    mapper = Mapper(cfg, frames, radius_of_scene=radius, render_fn=render_fn, device=device)
    rows = []
    t_start = time.perf_counter()
    bar = tqdm(positions, desc="reconstruct: map", disable=not progress)
    for i in bar:
        r = mapper.map_frame(i)
        if r is None:
            continue
        rows.append(dict(frame=r.frame, psnr=r.psnr, depth_l1=r.depth_l1, n_gaussians=r.n_gaussians, seconds=r.seconds, kind="mapping"))
        bar.set_postfix(n=r.n_gaussians, psnr=f"{r.psnr:.1f}")
    t_map = time.perf_counter() - t_start
    if not mapper.mapped:
        raise UserError(
            f"reconstruct: none of the {len(positions)} mapped frames has valid depth (all depth = 0); "
            "check the explore stage's depth output or lower recon.frame_stride"
        )
    eval_rows, comps = evaluate(mapper, progress, cfg.n_comparisons)
    metrics = pd.DataFrame(rows + eval_rows, columns=["frame", "psnr", "depth_l1", "n_gaussians", "seconds", "kind"])
    metrics = metrics.astype({"frame": "int32", "psnr": "float64", "depth_l1": "float64", "n_gaussians": "int64", "seconds": "float64"})
    ev = metrics[metrics.kind == "eval"]
    summary = dict(
        keyframes=bool(cfg.keyframes),
        mean_psnr=float(np.nanmean(ev.psnr)) if ev.psnr.notna().any() else float("nan"),
        eval_frames_without_depth=int(ev.depth_l1.isna().sum()),
        mean_depth_l1=float(np.nanmean(ev.depth_l1)) if ev.depth_l1.notna().any() else float("nan"),
        n_gaussians=len(mapper.gaussians),
        n_frames=len(frames),
        n_mapped=len(mapper.mapped),
        skipped_no_depth=len(mapper.skipped_no_depth),
        skipped_frames=mapper.skipped_no_depth,
        render_width=frames.intr.width,
        render_height=frames.intr.height,
        scene_radius=float(radius),
        mapping_seconds=float(t_map),
    )
    return ReconResult(mapper.gaussians, metrics, comps, summary)
