"""Two-level codebook over the learned instance features, refined by straight-through quantisation.

1. Coarse level: k-means with ``k1`` clusters over ``[feature, position x pos_weight]``
   (position in metres), so a coarse cluster is a region of the house.
2. Straight-through refinement: the quantised feature of a Gaussian (its cluster centre) is
   rendered and pulled toward the per-mask pseudo-label (the mean rendered *raw* feature of
   the mask, detached). ``q = c[a] + f - f.detach()`` has the value of the centre and passes
   the gradient to both the centre and the raw feature f, so Gaussians drift toward the
   cluster their mask agrees on; every ``reassign_every`` steps they are re-assigned.
3. Fine level: inside each coarse cluster, k-means with ``k2`` clusters over the feature alone,
   then the same straight-through refinement on the fine centres.

Entry id = coarse * k2 + fine (``k1 * k2`` entries, 960 by default; the paper's 32 x 5 = 160). Empty clusters are
re-seeded by :func:`pipeline.memory.kmeans.kmeans` and in every re-assignment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from pipeline.errors import StageFailed, UserError
from pipeline.memory.data import View
from pipeline.memory.features import mask_means, subsample_per_group, view_pixels
from pipeline.memory.kmeans import kmeans, nearest, reseed_empty
from pipeline.memory.render import RenderFn, normalised_by_alpha


@dataclass
class Codebook:
    coarse: torch.Tensor          # [N] int64 coarse cluster, -1 = excluded Gaussian
    fine: torch.Tensor            # [N] int64 fine cluster within the coarse one, -1 = excluded
    centres: torch.Tensor         # [k1 * k2, d] entry instance features
    coarse_centres: torch.Tensor  # [k1, d + 3] coarse centres (feature, position x pos_weight)
    k1: int
    k2: int
    raw: torch.Tensor             # [N, d] raw features after the straight-through refinement

    @property
    def entry(self) -> torch.Tensor:
        """[N] int64 entry id coarse * k2 + fine, -1 = excluded."""
        return torch.where(self.coarse >= 0, self.coarse * self.k2 + self.fine, torch.full_like(self.coarse, -1))

    @property
    def n_entries(self) -> int:
        return self.k1 * self.k2


def quantise_st(feat: torch.Tensor, centres: torch.Tensor, assign: torch.Tensor) -> torch.Tensor:
    """Straight-through quantisation: value ``centres[assign]``, gradient to both ``centres`` and ``feat``.

    feat [N, d], centres [K, d], assign [N] in 0..K-1 -> [N, d].
    """
    return centres[assign] + feat - feat.detach()


def st_loss(render_fn: RenderFn, view: View, feat: torch.Tensor, quantised: torch.Tensor, cfg_feat,
            max_pixels: int, generator: torch.Generator) -> torch.Tensor:
    """Mean L1 between the rendered quantised features and each pixel's mask pseudo-label.

    The pseudo-label of a mask is the mean rendered (un-quantised) feature over its pixels, detached.
    """
    with torch.no_grad():
        f_img, alpha = render_fn(view, feat.detach())
        idx, lab = view_pixels(view, alpha, cfg_feat.min_silhouette)
        keep = subsample_per_group(lab, max_pixels, generator)
        idx, lab = idx[keep], lab[keep]
        fn = normalised_by_alpha(f_img, alpha).reshape(-1, feat.shape[1])[idx]
        mu, _ = mask_means(fn, lab, view.n_masks)
    q_img, q_alpha = render_fn(view, quantised)
    qn = normalised_by_alpha(q_img, q_alpha).reshape(-1, feat.shape[1])[idx]
    if qn.shape[0] == 0:
        return quantised.sum() * 0
    return (qn - mu[lab]).abs().sum(1).mean()


def _refine(render_fn: RenderFn, raw: torch.Tensor, centres: torch.Tensor, reassign, views: list[View], cfg,
            cfg_feat, generator: torch.Generator, progress: bool, desc: str) -> tuple[torch.Tensor, torch.Tensor]:
    """Straight-through steps on (raw [N, d], centres [K, d]); ``reassign(fnorm, centres) -> assign``."""
    raw = raw.clone().requires_grad_(True)
    centres = centres.clone().requires_grad_(True)
    opt = torch.optim.Adam([raw, centres], lr=cfg.lr)
    assign = reassign(F.normalize(raw.detach(), dim=1), centres.detach())
    order: list[int] = []
    for it in tqdm(range(cfg.st_iters), desc=desc, disable=not progress, leave=False):
        if not order:
            order = torch.randperm(len(views), generator=generator).tolist()
        view = views[order.pop()]
        fnorm = F.normalize(raw, dim=1)
        valid = assign >= 0
        q = torch.zeros_like(fnorm)
        q = torch.where(valid[:, None], quantise_st(fnorm, centres, assign.clamp_min(0)), q)
        loss = st_loss(render_fn, view, fnorm, q, cfg_feat, cfg_feat.max_pixels_per_mask, generator)
        if not torch.isfinite(loss):
            raise StageFailed(f"memory: non-finite straight-through loss at step {it} (frame {view.frame})")
        opt.zero_grad(set_to_none=True)
        if loss.requires_grad:
            loss.backward()
            opt.step()
        if cfg.reassign_every and (it + 1) % cfg.reassign_every == 0:
            assign = reassign(F.normalize(raw.detach(), dim=1), centres.detach())
    return raw.detach(), centres.detach()


def covered_area_m2(means: torch.Tensor, cell_m: float) -> float:
    """Ground-plane (x, z) area in m^2 of the ``cell_m`` cells holding at least one of ``means`` [N, 3]."""
    if len(means) == 0:
        return 0.0
    cells = torch.floor(means[:, [0, 2]] / float(cell_m)).long()                   # [N, 2]
    return float(torch.unique(cells, dim=0).shape[0]) * float(cell_m) ** 2


def auto_size(means: torch.Tensor, views: list[View], cfg) -> tuple[int, int]:
    """Score-free codebook size (k1, k2) from the scene: k1 = covered area / ``area_per_coarse_m2``,
    k2 = mean masks per view x ``fine_per_mask``, rounded and clipped to ``k1_range`` / ``k2_range``.

    ``means`` [N, 3]: the Gaussians that enter the codebook (world metres); ``views``: training views.
    """
    area = covered_area_m2(means, cfg.area_cell_m)
    masks = float(np.mean([v.n_masks for v in views])) if views else 0.0
    k1 = int(np.clip(round(area / float(cfg.area_per_coarse_m2)), *cfg.k1_range))
    k2 = int(np.clip(round(masks * float(cfg.fine_per_mask)), *cfg.k2_range))
    return k1, k2


def codebook_size(means: torch.Tensor, views: list[View], cfg) -> tuple[int, int]:
    """(k1, k2): ``cfg.k1, cfg.k2`` (``sizing=fixed``) or :func:`auto_size` (``sizing=auto``)."""
    if cfg.sizing == "fixed":
        return int(cfg.k1), int(cfg.k2)
    if cfg.sizing == "auto":
        return auto_size(means, views, cfg)
    raise UserError(f"memory.codebook.sizing must be fixed or auto, got {cfg.sizing!r}")


def build_codebook(render_fn: RenderFn, raw: torch.Tensor, means: torch.Tensor, opacity: torch.Tensor,
                   views: list[View], cfg, cfg_feat, generator: torch.Generator,
                   progress: bool = False, seen_weight: torch.Tensor | None = None) -> Codebook:
    """Two-level codebook of the raw features raw [N, d] of Gaussians at ``means`` [N, 3] (metres).

    Gaussians with opacity < ``cfg.min_opacity`` or, when ``seen_weight`` [N] (total compositing
    weight over the training views) is given, with seen_weight < ``cfg.min_seen_weight`` get no
    entry (-1): their features were never trained, so they would only fill entries with noise.
    The size is :func:`codebook_size` (``cfg.sizing``) over the included Gaussians.
    """
    n, d = raw.shape
    include = opacity >= cfg.min_opacity                                            # [N]
    if seen_weight is not None:
        include &= seen_weight >= cfg.min_seen_weight
    inc_idx = torch.nonzero(include).flatten()
    if len(inc_idx) == 0:
        raise StageFailed(f"memory: no Gaussian has opacity >= memory.codebook.min_opacity={cfg.min_opacity} "
                          f"and seen weight >= memory.codebook.min_seen_weight={cfg.min_seen_weight}")
    (k1, k2), w = codebook_size(means[inc_idx], views, cfg), cfg.pos_weight
    pos_w = means * w                                                               # [N, 3]

    # ---- coarse level ---------------------------------------------------------------------------
    fnorm = F.normalize(raw, dim=1)
    x = torch.cat([fnorm, pos_w], 1)[inc_idx]                                       # [n_inc, d + 3]
    km = kmeans(x, min(k1, len(inc_idx)), cfg.kmeans_iters, generator)
    c_centres = torch.zeros(k1, d + 3)
    c_centres[: km.centres.shape[0]] = km.centres
    c_pos = c_centres[:, d:].clone()                                                # [k1, 3] fixed per step

    def coarse_reassign(fn: torch.Tensor, cf: torch.Tensor) -> torch.Tensor:
        a = torch.full((n,), -1, dtype=torch.long)
        xx = torch.cat([fn, pos_w], 1)[inc_idx]
        cc = torch.cat([cf, c_pos], 1)
        ai, dist = nearest(xx, cc)
        counts = torch.bincount(ai, minlength=k1)
        if (counts == 0).any() and len(inc_idx) >= k1:
            cc = cc.clone()
            reseed_empty(xx, cc, ai, dist, counts)
            cf.copy_(cc[:, :d])                                                     # keep re-seeded centres
            c_pos.copy_(cc[:, d:])
        a[inc_idx] = ai
        return a

    if cfg.st_iters > 0:
        raw, cf = _refine(render_fn, raw, c_centres[:, :d], coarse_reassign, views, cfg, cfg_feat, generator,
                          progress, "memory: coarse codebook")
        c_centres = torch.cat([cf, c_pos], 1)
        fnorm = F.normalize(raw, dim=1)
    coarse = coarse_reassign(fnorm, c_centres[:, :d].clone())

    # ---- fine level -----------------------------------------------------------------------------
    fine = torch.full((n,), -1, dtype=torch.long)
    centres = torch.zeros(k1 * k2, d)
    for c in range(k1):
        members = torch.nonzero(coarse == c).flatten()
        if len(members) == 0:
            continue
        kf = min(k2, len(members))
        r = kmeans(fnorm[members], kf, cfg.kmeans_iters, generator)
        fine[members] = r.assign
        centres[c * k2: c * k2 + kf] = r.centres
        if kf < k2:                                  # surplus entries of a tiny cluster stay empty
            centres[c * k2 + kf: (c + 1) * k2] = r.centres[:1]

    def fine_reassign(fn: torch.Tensor, cf: torch.Tensor) -> torch.Tensor:
        a = torch.full((n,), -1, dtype=torch.long)
        ok = coarse >= 0
        cand = cf.reshape(k1, k2, d)[coarse[ok]]                                    # [n_ok, k2, d]
        dist = ((cand - fn[ok][:, None, :]) ** 2).sum(-1)                           # [n_ok, k2]
        a[ok] = coarse[ok] * k2 + dist.argmin(1)
        return a

    if cfg.st_iters > 0:
        raw, centres = _refine(render_fn, raw, centres, fine_reassign, views, cfg, cfg_feat, generator,
                               progress, "memory: fine codebook")
        fnorm = F.normalize(raw, dim=1)
        entry = fine_reassign(fnorm, centres)
        fine = torch.where(entry >= 0, entry - coarse.clamp_min(0) * k2, entry)
    return Codebook(coarse, fine, centres, c_centres, k1, k2, raw)
