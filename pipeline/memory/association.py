"""2D-3D association: codebook entries <-> masks, giving each entry a vision-language feature.

Per view, one rasteriser pass (no gradient) renders ``E`` one-hot entry channels
together with the ``d`` instance-feature channels (with a
:class:`~pipeline.memory.render.WeightCache`, the same numbers come from summing the
compositing weights per (pixel, entry) key, :meth:`~pipeline.memory.render.WeightCache.label_pairs`,
so no [P, E] image is built and 960 entries cost what 160 do). Channel ``e`` of a pixel is
the alpha-compositing weight of entry ``e``'s Gaussians there, so the
silhouettes of all entries come out at once, occlusion included (an entry
hidden behind another has no silhouette there, as in the mask).

For every (entry e, mask m) of the view::

    score = IoU(silhouette_e, mask_m) * max(0, 1 - |inst_e - mu_m|_1)

where ``inst_e`` is the entry's instance feature and ``mu_m`` the mask's mean
rendered instance feature. A pair is accepted above ``threshold``; with
``one_mask_per_entry`` an entry keeps only its best mask in a view. The entry's
language feature is the mean (or score-weighted mean) of the vision-language
features of all accepted masks over all views, L2-normalised; its occupancy is
the number of views with an accepted mask. Entries with occupancy below
``min_occupancy`` are dropped (``keep`` false).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tqdm import tqdm

from pipeline.memory.data import View
from pipeline.memory.features import mask_means
from pipeline.memory.render import RenderFn, normalised_by_alpha


@dataclass
class Association:
    language: torch.Tensor     # [E, D] L2-normalised language feature (zero row where never matched)
    occupancy: torch.Tensor    # [E] int64 views with an accepted mask
    n_matches: torch.Tensor    # [E] int64 accepted (view, mask) pairs
    keep: torch.Tensor         # [E] bool occupancy >= min_occupancy
    mask_matched: torch.Tensor  # [R] bool rows of the mask table matched to some entry
    pair_entry: torch.Tensor   # [A] int64 entry of every accepted (view, mask) pair, in view order
    pair_row: torch.Tensor     # [A] int64 mask-table row of the same pair (diagnostics: pipeline/eval/diagnose.py)


def pair_scores(sil: torch.Tensor, labels: torch.Tensor, n_masks: int, inst: torch.Tensor, mask_inst: torch.Tensor,
                distance: str = "l1") -> tuple[torch.Tensor, torch.Tensor]:
    """(scores [E, M], IoU [E, M]) of one view from dense silhouettes.

    sil [P, E] bool entry silhouettes, labels [P] local mask index (-1 none), inst [E, d] entry
    instance features, mask_inst [M, d] mask mean instance features.
    """
    pix, ent = sil.nonzero(as_tuple=True)
    return pair_scores_sparse(pix, ent, sil.shape[1], labels, n_masks, inst, mask_inst, distance)


def pair_scores_sparse(pix: torch.Tensor, ent: torch.Tensor, n_entries: int, labels: torch.Tensor, n_masks: int,
                       inst: torch.Tensor, mask_inst: torch.Tensor, distance: str = "l1"
                       ) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`pair_scores` with the silhouettes given as (pixel [S], entry [S]) pairs (no [P, E] matrix)."""
    lab = labels[pix]
    ok = lab >= 0
    inter = torch.bincount(ent[ok] * n_masks + lab[ok], minlength=n_entries * n_masks)
    inter = inter.view(n_entries, n_masks).to(torch.float32)                # [E, M] pixels in both
    e_area = torch.bincount(ent, minlength=n_entries).to(torch.float32)     # [E]
    m_area = torch.bincount(labels[labels >= 0], minlength=n_masks).to(torch.float32)  # [M]
    union = e_area[:, None] + m_area[None, :] - inter
    iou = inter / union.clamp_min(1.0)
    l1 = (inst[:, None, :] - mask_inst[None, :, :]).abs().sum(-1)          # [E, M]
    if distance == "l1_mean":
        l1 = l1 / inst.shape[1]
    elif distance != "l1":
        raise ValueError(f"memory.association.distance must be l1 or l1_mean, got {distance!r}")
    return iou * (1 - l1).clamp_min(0), iou


def associate(render_fn: RenderFn, entry: torch.Tensor, n_entries: int, inst: torch.Tensor, feat: torch.Tensor,
              views: list[View], mask_features: torch.Tensor, cfg, min_silhouette: float,
              progress: bool = False) -> Association:
    """Associate entries (entry [N] in -1..E-1, inst [E, d]) with the views' masks.

    feat [N, d] are the (normalised) per-Gaussian instance features rendered for the masks'
    mean instance feature; mask_features [R, D] the vision-language features of the mask table.
    """
    n, d = feat.shape
    e_count = n_entries
    sparse = hasattr(render_fn, "label_channels")     # WeightCache: entry channels by scatter, no [N, E]
    if not sparse:
        onehot = torch.zeros(n, e_count + d)
        ok = entry >= 0
        onehot[ok.nonzero().flatten(), entry[ok]] = 1.0
        onehot[:, e_count:] = feat
    lang_sum = torch.zeros(e_count, mask_features.shape[1])
    w_sum = torch.zeros(e_count)
    occupancy = torch.zeros(e_count, dtype=torch.long)
    n_matches = torch.zeros(e_count, dtype=torch.long)
    mask_matched = torch.zeros(mask_features.shape[0], dtype=torch.bool)
    pairs_e, pairs_r = [], []
    for view in tqdm(views, desc="memory: association", disable=not progress, leave=False):
        with torch.no_grad():
            if sparse:
                f_img, alpha = render_fn(view, feat)                              # [H, W, d], [H, W]
                pix, ent = render_fn.label_pairs(view, entry, e_count, cfg.entry_silhouette)  # [S], [S]
                f_img = f_img.reshape(-1, d)
            else:
                img, alpha = render_fn(view, onehot)                              # [H, W, E + d], [H, W]
                img = img.reshape(-1, e_count + d)
                pix, ent = (img[:, :e_count] > cfg.entry_silhouette).nonzero(as_tuple=True)
                f_img = img[:, e_count:]
        labels = view.labels.reshape(-1)
        good = (labels >= 0) & (alpha.reshape(-1) >= min_silhouette)
        fn = normalised_by_alpha(f_img, alpha.reshape(-1))
        mask_inst, counts = mask_means(fn[good], labels[good], view.n_masks)   # [M, d]
        scores, _ = pair_scores_sparse(pix, ent, e_count, labels, view.n_masks, inst, mask_inst, cfg.distance)
        scores[:, counts == 0] = 0
        accept = scores > cfg.threshold                                       # [E, M]
        if cfg.one_mask_per_entry:
            best = scores.argmax(1)
            only = torch.zeros_like(accept)
            only[torch.arange(e_count), best] = True
            accept &= only
        ei, mi = accept.nonzero(as_tuple=True)
        if len(ei) == 0:
            continue
        rows = view.rows[mi]
        w = scores[ei, mi] if cfg.weighting == "score" else torch.ones(len(ei))
        lang_sum.index_add_(0, ei, mask_features[rows] * w[:, None])
        w_sum.index_add_(0, ei, w)
        n_matches.index_add_(0, ei, torch.ones_like(ei))
        occupancy[torch.unique(ei)] += 1
        mask_matched[rows] = True
        pairs_e.append(ei)
        pairs_r.append(rows)
    language = F.normalize(lang_sum / w_sum.clamp_min(1e-12)[:, None], dim=1)
    language[w_sum == 0] = 0
    return Association(language, occupancy, n_matches, occupancy >= cfg.min_occupancy, mask_matched,
                       _cat(pairs_e), _cat(pairs_r))


def _cat(parts: list[torch.Tensor]) -> torch.Tensor:
    return torch.cat(parts).long() if parts else torch.zeros(0, dtype=torch.long)
