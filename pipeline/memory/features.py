"""Instance-feature learning: per-Gaussian d-dim features splatted and pulled into per-mask clusters.

Losses (OpenGaussian-style, from the description in DESIGN.md):

* cohesion: mean Euclidean distance of each pixel's rendered feature to the
  mean rendered feature of its mask;
* separation: mean over pairs of masks in the view of
  ``1 / (|mu_a - mu_b|^2 + eps)``, pairs weighted by rank of closeness
  (the closest pair weight 1, decaying geometrically with rank), so the
  nearly-merged pairs are pushed apart most.

Rendered features are divided by the silhouette (a weighted mean of the
contributors, comparable at object borders) and only pixels with
silhouette >= ``min_silhouette`` count.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tqdm import tqdm

from pipeline.errors import StageFailed
from pipeline.memory.data import View
from pipeline.memory.render import RenderFn, normalised_by_alpha


def mask_means(feat: torch.Tensor, lab: torch.Tensor, m: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean feature per mask.

    feat [P, d] pixel features, lab [P] mask index 0..m-1 (every entry valid) ->
    (means [m, d], pixel counts [m]); masks without pixels get a zero mean and count 0.
    """
    sums = torch.zeros(m, feat.shape[1], dtype=feat.dtype, device=feat.device).index_add(0, lab, feat)
    counts = torch.bincount(lab, minlength=m)
    return sums / counts.clamp_min(1)[:, None].to(feat.dtype), counts


def cohesion_loss(feat: torch.Tensor, lab: torch.Tensor, mu: torch.Tensor) -> torch.Tensor:
    """Mean distance |feat_p - mu_{lab_p}| over pixels; feat [P, d], lab [P], mu [m, d]."""
    if feat.shape[0] == 0:
        return feat.sum() * 0
    return (feat - mu[lab]).norm(dim=1).mean()


def separation_loss(mu: torch.Tensor, eps: float = 0.1, rank_decay: float = 0.5) -> torch.Tensor:
    """Rank-weighted mean of 1 / (|mu_a - mu_b|^2 + eps) over pairs a < b of mask means mu [m, d]."""
    m = mu.shape[0]
    if m < 2:
        return mu.sum() * 0
    ia, ib = torch.triu_indices(m, m, offset=1, device=mu.device)
    d2 = ((mu[ia] - mu[ib]) ** 2).sum(1)                            # [pairs]
    inv = 1.0 / (d2 + eps)
    rank = torch.empty_like(d2)
    rank[torch.argsort(d2.detach())] = torch.arange(len(d2), dtype=d2.dtype, device=d2.device)
    w = rank_decay ** (rank / max(len(d2) - 1, 1))                   # closest pair: 1, farthest: rank_decay
    return (w * inv).sum() / w.sum()


def subsample_per_group(lab: torch.Tensor, cap: int, generator: torch.Generator) -> torch.Tensor:
    """Indices into lab [P] keeping at most ``cap`` random elements of every label value (cap 0 = all)."""
    n = lab.shape[0]
    if cap <= 0 or n == 0:
        return torch.arange(n, device=lab.device)
    prio = torch.rand(n, generator=generator).to(lab.device)
    order = torch.argsort(lab.double() * 2 + prio.double())         # grouped by label, random within
    sl = lab[order]
    start = torch.ones_like(sl, dtype=torch.bool)
    start[1:] = sl[1:] != sl[:-1]
    first = torch.cummax(torch.where(start, torch.arange(n, device=lab.device), torch.zeros_like(sl)), 0).values
    within = torch.arange(n, device=lab.device) - first
    return order[within < cap]


def view_pixels(view: View, alpha: torch.Tensor, min_silhouette: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(flat pixel indices [P], their local mask index [P]) of mask pixels with silhouette >= threshold."""
    lab = view.labels.reshape(-1)
    ok = (lab >= 0) & (alpha.detach().reshape(-1) >= min_silhouette)
    idx = torch.nonzero(ok).flatten()
    return idx, lab[idx]


def instance_losses(feat_img: torch.Tensor, alpha: torch.Tensor, view: View, cfg, generator: torch.Generator):
    """(total, cohesion, separation) losses of one rendered view (feat_img [H, W, d], alpha [H, W])."""
    idx, lab = view_pixels(view, alpha, cfg.min_silhouette)
    keep = subsample_per_group(lab, cfg.max_pixels_per_mask, generator)
    idx, lab = idx[keep], lab[keep]
    fn = normalised_by_alpha(feat_img, alpha).reshape(-1, feat_img.shape[-1])[idx]   # [P, d]
    mu, counts = mask_means(fn, lab, view.n_masks)
    coh = cohesion_loss(fn, lab, mu)
    sep = separation_loss(mu[counts > 0], cfg.separation_eps, cfg.separation_rank_decay)
    return cfg.cohesion_weight * coh + cfg.separation_weight * sep, coh, sep


def learn_instance_features(render_fn: RenderFn, n: int, views: list[View], cfg, dim: int,
                            generator: torch.Generator, progress: bool = False) -> tuple[torch.Tensor, list[dict]]:
    """Optimise raw per-Gaussian features [n, dim] (returned un-normalised) against the views' masks.

    One view per step, visiting the views in a fresh random order each epoch. Returns the raw
    features and a loss history (one dict per step).
    """
    raw = (cfg.init_scale * torch.randn(n, dim, generator=generator)).requires_grad_(True)
    opt = torch.optim.Adam([raw], lr=cfg.lr)
    history: list[dict] = []
    order: list[int] = []
    for it in tqdm(range(cfg.iters), desc="memory: instance features", disable=not progress, leave=False):
        if not order:
            order = torch.randperm(len(views), generator=generator).tolist()
        view = views[order.pop()]
        feat_img, alpha = render_fn(view, F.normalize(raw, dim=1))
        total, coh, sep = instance_losses(feat_img, alpha, view, cfg, generator)
        if not torch.isfinite(total):
            raise StageFailed(f"memory: non-finite instance-feature loss at step {it} (view of frame {view.frame})")
        opt.zero_grad(set_to_none=True)
        if total.requires_grad:
            total.backward()
            opt.step()
        history.append({"step": it, "loss": float(total.detach()), "cohesion": float(coh.detach()),
                        "separation": float(sep.detach())})
    return raw.detach(), history
