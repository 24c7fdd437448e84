"""``segmenter=sim``: the simulator's instance buffer with a controllable error model.

Order of the errors (each a knob of :class:`SimSegmenterConfig`):

1. drop: instances under ``min_area_px`` pixels, instances whose mean valid
   depth is beyond ``max_depth_m``, and any instance with ``drop_prob``;
2. merge: each pair of touching surviving instances with ``merge_prob``
   (transitively: merged groups can grow);
3. split: each mask covering more than ``split_min_frac`` of the image, with
   ``split_prob``, into two halves across its principal axis at the median;
4. erode: ``erode_px`` rings of boundary pixels removed from every mask;
5. masks under ``min_area_px`` after all that are dropped; relabel by area.

Randomness comes from ``perception.seed`` and the frame's content, so a frame
always gets the same masks.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from pipeline.errors import UserError
from pipeline.perception.config import SimSegmenterConfig
from pipeline.perception.masks import NONE, erode, frame_rng, mean_depth, relabel, touching_pairs


class SimSegmenter:
    name = "sim"

    def __init__(self, cfg: SimSegmenterConfig, seed: int = 0, max_masks: int = 255):
        self.cfg = cfg
        self.seed = int(seed)
        self.max_masks = int(max_masks)

    def segment(self, rgb: np.ndarray, depth: np.ndarray | None, instance: np.ndarray | None = None) -> np.ndarray:
        return self.segment_with_scores(rgb, depth, instance)[0]

    def segment_with_scores(self, rgb, depth, instance=None) -> tuple[np.ndarray, np.ndarray]:
        """-> (labels [H, W] int16, -1 none; scores [M] float32)."""
        if instance is None:
            raise UserError("segmenter=sim needs the simulator's instance buffer (procedural scenes only); "
                            "use perception.segmenter=classical or sam for recorded scenes")
        c = self.cfg
        inst = np.asarray(instance).astype(np.int64)
        H, W = inst.shape
        rng = frame_rng(self.seed, inst, salt=1)

        # 1. drop ---------------------------------------------------------------------------
        ids, dense = np.unique(np.where(inst >= 0, inst, -1), return_inverse=True)
        dense = dense.reshape(H, W)
        if ids.size and ids[0] < 0:
            dense = dense - 1                      # -1 stays -1, instances become 0..K-1
            ids = ids[1:]
        K = len(ids)
        if K == 0:
            return np.full((H, W), NONE, np.int16), np.zeros(0, np.float32)
        area = np.bincount(dense[dense >= 0], minlength=K)
        depth_k = mean_depth(dense, depth, K)
        keep = area >= c.min_area_px
        keep &= ~(np.nan_to_num(depth_k, nan=0.0) > c.max_depth_m)
        keep &= rng.random(K) >= c.drop_prob
        lab = np.where((dense >= 0) & keep[np.maximum(dense, 0)], dense, NONE)

        # 2. merge touching pairs -------------------------------------------------------------
        pairs = touching_pairs(lab)
        merged = np.zeros(K, bool)
        group = np.arange(K)
        if len(pairs):
            sel = pairs[rng.random(len(pairs)) < c.merge_prob]
            if len(sel):
                g = coo_matrix((np.ones(len(sel)), (sel[:, 0], sel[:, 1])), shape=(K, K))
                _, group = connected_components(g, directed=False)
                sizes = np.bincount(group, minlength=group.max() + 1)
                merged = sizes[group] > 1
        lab = np.where(lab >= 0, group[np.maximum(lab, 0)], NONE)
        score_of = {int(group[k]): (c.score_merged if merged[k] else c.score_clean) for k in range(K)}

        # 3. split large masks ------------------------------------------------------------------
        next_id = int(group.max()) + 1
        gid, garea = np.unique(lab[lab >= 0], return_counts=True)
        for g_, a_ in zip(gid, garea):
            if a_ <= c.split_min_frac * H * W or rng.random() >= c.split_prob:
                continue
            ys, xs = np.nonzero(lab == g_)
            pts = np.stack([xs, ys], 1).astype(np.float64)
            pts -= pts.mean(0)
            _, _, vt = np.linalg.svd(pts, full_matrices=False)
            proj = pts @ vt[0]
            side = proj > np.median(proj)
            lab[ys[side], xs[side]] = next_id
            score_of[next_id] = c.score_split
            score_of[int(g_)] = min(score_of[int(g_)], c.score_split)
            next_id += 1

        # 4. erode, 5. final filter ---------------------------------------------------------------
        lab = erode(lab, c.erode_px)
        return relabel(lab, min_area=c.min_area_px, max_masks=self.max_masks, scores=score_of)
