"""``segmenter=classical``: weights-free graph-based RGB-D segmentation.

Felzenszwalb-Huttenlocher graph segmentation on the 4-neighbour pixel grid,
with an edge weight that combines three cues (each divided by its scale in
:class:`ClassicalSegmenterConfig`, then the Euclidean norm):

* colour: CIELAB distance of the (slightly blurred) pixels;
* depth discontinuity: the change of inverse depth across the edge minus the
  change predicted by the neighbouring edges (zero on any plane, however
  slanted), relative to the nearer surface; only where both depths are valid;
* surface normal change: 1 - n_a . n_b, normals from the back-projected depth.

For speed the exact algorithm runs on a region graph: edges below
``pre_merge`` are first joined unconditionally (connected components; the
Felzenszwalb criterion would accept them anyway for all regions smaller than
k / pre_merge pixels), each region's internal difference Int(C) starts as its
largest joined edge, then the region edges are visited in increasing weight
with the usual criterion w <= min(Int(C1) + k/|C1|, Int(C2) + k/|C2|), then
regions under ``min_size_px`` are merged along their weakest edge. It reads
RGB and depth only, never the simulator's instance buffer.

Score of a mask: the share of its outline whose edge weight is at least 1
(a crisp boundary in at least one cue).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from pipeline.errors import UserError
from pipeline.perception.config import ClassicalSegmenterConfig
from pipeline.perception.masks import relabel


def _one_sided(P: np.ndarray, q: np.ndarray, ok: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Tangent [H, W, 3] along ``axis`` from the forward or backward difference, whichever side is
    more planar (smaller change of the inverse-depth difference over the next step), so a pixel next
    to a crease or a depth discontinuity takes its tangent from its own surface. Also its validity."""
    P = np.moveaxis(P, axis, 1)
    q = np.moveaxis(q, axis, 1)
    ok = np.moveaxis(ok, axis, 1)
    H, W = q.shape
    inf = np.full((H, 1), np.inf)
    g = q[:, 1:] - q[:, :-1]                                            # [H, W-1] forward at x
    gv = ok[:, 1:] & ok[:, :-1]
    g = np.where(gv, g, np.nan)
    curv = np.abs(g[:, 1:] - g[:, :-1])                                 # [H, W-2] between edges x, x+1
    curv = np.where(np.isnan(curv), np.inf, curv)
    # forward side of pixel x uses edges x, x+1; backward side uses edges x-1, x-2
    cf = np.concatenate([curv, inf, inf], axis=1)                       # [H, W]
    cb = np.concatenate([inf, inf, curv], axis=1)
    fwd_ok = np.concatenate([gv, np.zeros((H, 1), bool)], axis=1)
    bwd_ok = np.concatenate([np.zeros((H, 1), bool), gv], axis=1)
    # with a single usable edge on a side, fall back to it
    cf = np.where(fwd_ok & np.isinf(cf), 1e9, cf)
    cb = np.where(bwd_ok & np.isinf(cb), 1e9, cb)
    use_f = fwd_ok & (~bwd_ok | (cf <= cb))
    D = np.zeros_like(P)
    D[:, :-1] = P[:, 1:] - P[:, :-1]
    Db = np.zeros_like(P)
    Db[:, 1:] = P[:, 1:] - P[:, :-1]
    T = np.where(use_f[..., None], D, Db)
    return np.moveaxis(T, 1, axis), np.moveaxis(fwd_ok | bwd_ok, 1, axis)


def depth_normals(depth: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals [H, W, 3] (OpenCV camera frame) from depth [H, W] metres, and their validity [H, W] bool.

    Tangents are one-sided differences taken on the more planar side (see _one_sided), so
    normals do not mix two surfaces at creases or depth discontinuities.
    """
    z = np.asarray(depth, np.float64)
    ok = np.isfinite(z) & (z > 0)
    z = np.where(ok, z, 0.0)
    H, W = z.shape
    if H < 2 or W < 2:
        return np.zeros((H, W, 3)), np.zeros((H, W), bool)
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    P = np.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], axis=-1)          # [H, W, 3]
    q = np.where(ok, 1.0 / np.where(ok, z, 1.0), 0.0)
    du, oku = _one_sided(P, q, ok, axis=1)
    dv, okv = _one_sided(P, q, ok, axis=0)
    n = np.cross(du, dv)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    n = n / np.maximum(norm, 1e-12)
    return n, ok & oku & okv & (norm[..., 0] > 0)


def _jumps_along(q: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Relative inverse-depth discontinuity of the edges along axis 1 of ``q`` [H, W] -> [H, W-1].

    Inverse depth is affine in pixel coordinates on a plane, so a plane's
    consecutive differences are equal; an edge's jump is how far its difference
    departs from the more similar of its two neighbouring edges, relative to the
    nearer surface's inverse depth. 0 where either end has no valid depth.
    """
    g = q[:, 1:] - q[:, :-1]                                     # [H, W-1]
    if g.shape[1] == 0:
        return g
    gp = np.pad(g, ((0, 0), (1, 1)), mode="edge")
    left, right = gp[:, :-2], gp[:, 2:]
    pred = np.where(np.abs(left - g) < np.abs(right - g), left, right)
    rel = np.abs(g - pred) / np.maximum(np.maximum(q[:, 1:], q[:, :-1]), 1e-9)
    return np.where(ok[:, 1:] & ok[:, :-1], rel, 0.0)


def depth_jumps(z: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth-discontinuity strength of the right [H, W-1] and down [H-1, W] edges (see _jumps_along)."""
    q = np.where(ok, 1.0 / np.where(ok, z, 1.0), 0.0)
    return _jumps_along(q, ok), _jumps_along(q.T, ok.T).T


class _UnionFind:
    def __init__(self, size: np.ndarray, internal: np.ndarray):
        self.parent = list(range(len(size)))
        self.size = [int(s) for s in size]
        self.internal = [float(x) for x in internal]

    def find(self, a: int) -> int:
        p = self.parent
        root = a
        while p[root] != root:
            root = p[root]
        while p[a] != root:
            p[a], a = root, p[a]
        return root

    def union(self, a: int, b: int, w: float) -> None:
        if self.size[a] < self.size[b]:
            a, b = b, a
        self.parent[b] = a
        self.size[a] += self.size[b]
        self.internal[a] = max(self.internal[a], self.internal[b], w)


class ClassicalSegmenter:
    name = "classical"

    def __init__(self, cfg: ClassicalSegmenterConfig, intrinsics=None, max_masks: int = 255):
        self.cfg = cfg
        self.intrinsics = intrinsics        # pipeline.camera.Intrinsics or None (then hfov_deg is used)
        self.max_masks = int(max_masks)

    def _intr(self, H: int, W: int) -> tuple[float, float, float, float]:
        k = self.intrinsics
        if k is not None and (k.width, k.height) == (W, H):
            return k.fx, k.fy, k.cx, k.cy
        if k is not None:
            s = W / k.width
            return k.fx * s, k.fy * s, (k.cx + 0.5) * s - 0.5, (k.cy + 0.5) * s - 0.5
        f = (W / 2.0) / np.tan(np.deg2rad(self.cfg.hfov_deg) / 2.0)
        return f, f, (W - 1) / 2.0, (H - 1) / 2.0

    def edge_weights(self, rgb: np.ndarray, depth: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Weights of the right [H, W-1] and down [H-1, W] neighbour edges."""
        c = self.cfg
        img = np.asarray(rgb, np.float32) / 255.0
        if c.blur_sigma > 0:
            img = cv2.GaussianBlur(img, (0, 0), c.blur_sigma)
        lab = cv2.cvtColor(img, cv2.COLOR_RGB2Lab).astype(np.float64)
        H, W = lab.shape[:2]
        terms_r = [np.linalg.norm(lab[:, 1:] - lab[:, :-1], axis=-1) / c.colour_scale]
        terms_d = [np.linalg.norm(lab[1:] - lab[:-1], axis=-1) / c.colour_scale]
        if depth is not None:
            z = np.asarray(depth, np.float64)
            ok = np.isfinite(z) & (z > 0)
            if ok.any():
                jr, jd = depth_jumps(z, ok)
                terms_r.append(jr / c.depth_rel_scale)
                terms_d.append(jd / c.depth_rel_scale)
                n, okn = depth_normals(z, *self._intr(H, W))
                for terms, a, b, oa, ob in ((terms_r, n[:, 1:], n[:, :-1], okn[:, 1:], okn[:, :-1]),
                                            (terms_d, n[1:], n[:-1], okn[1:], okn[:-1])):
                    dn = 1.0 - np.clip((a * b).sum(-1), -1.0, 1.0)
                    terms.append(np.where(oa & ob, dn / c.normal_scale, 0.0))
        wr = np.sqrt(sum(t ** 2 for t in terms_r))
        wd = np.sqrt(sum(t ** 2 for t in terms_d))
        return wr, wd

    def segment(self, rgb: np.ndarray, depth: np.ndarray | None, instance: np.ndarray | None = None) -> np.ndarray:
        return self.segment_with_scores(rgb, depth)[0]

    def segment_with_scores(self, rgb, depth, instance=None) -> tuple[np.ndarray, np.ndarray]:
        """-> (labels [H, W] int16, -1 none; scores [M] float32). ``instance`` is ignored on purpose."""
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise UserError(f"classical segmenter: expected RGB uint8 [H, W, 3], got {rgb.dtype} {rgb.shape}")
        c = self.cfg
        H, W = rgb.shape[:2]
        wr, wd = self.edge_weights(rgb, depth)
        idx = np.arange(H * W).reshape(H, W)
        ea = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
        eb = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
        ew = np.concatenate([wr.ravel(), wd.ravel()])

        # unconditional pre-merge of weak edges
        weak = ew < c.pre_merge
        g = coo_matrix((np.ones(weak.sum()), (ea[weak], eb[weak])), shape=(H * W, H * W))
        n_reg, reg = connected_components(g, directed=False)
        size = np.bincount(reg, minlength=n_reg)
        internal = np.zeros(n_reg)
        np.maximum.at(internal, reg[ea[weak]], ew[weak])

        # region graph: weakest edge per region pair, ascending
        ra, rb = reg[ea], reg[eb]
        cross = ra != rb
        pa_, pb_, pw = np.minimum(ra[cross], rb[cross]), np.maximum(ra[cross], rb[cross]), ew[cross]
        order = np.lexsort((pw, pb_, pa_))
        pa_, pb_, pw = pa_[order], pb_[order], pw[order]
        first = np.ones(len(pa_), bool)
        first[1:] = (pa_[1:] != pa_[:-1]) | (pb_[1:] != pb_[:-1])
        pa_, pb_, pw = pa_[first], pb_[first], pw[first]
        order = np.argsort(pw, kind="stable")
        pa_, pb_, pw = pa_[order].tolist(), pb_[order].tolist(), pw[order].tolist()

        uf = _UnionFind(size, internal)
        for a, b, w in zip(pa_, pb_, pw):
            a, b = uf.find(a), uf.find(b)
            if a != b and w <= min(uf.internal[a] + c.k / uf.size[a], uf.internal[b] + c.k / uf.size[b]):
                uf.union(a, b, w)
        for a, b, w in zip(pa_, pb_, pw):
            a, b = uf.find(a), uf.find(b)
            if a != b and (uf.size[a] < c.min_size_px or uf.size[b] < c.min_size_px):
                uf.union(a, b, w)
        root = np.array([uf.find(r) for r in range(n_reg)], np.int64)
        lab = root[reg].reshape(H, W)

        # score: share of the outline with a crisp edge (w >= 1)
        la, lb = lab.ravel()[ea], lab.ravel()[eb]
        bnd = la != lb
        ends = np.concatenate([la[bnd], lb[bnd]])
        crisp = np.concatenate([ew[bnd], ew[bnd]]) >= 1.0
        tot = np.bincount(ends, minlength=H * W)
        good = np.bincount(ends, weights=crisp.astype(np.float64), minlength=H * W)
        scores = {int(r): float(good[r] / tot[r]) if tot[r] else 1.0 for r in np.unique(lab)}
        return relabel(lab, min_area=c.min_area_px, max_masks=self.max_masks, scores=scores)
