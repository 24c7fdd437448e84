"""Feature splatting through the project's rasteriser (``pipeline.splat``), geometry frozen.

The memory never rasterises by itself. Two equivalent paths:

* :class:`FeatureRenderer` calls :func:`pipeline.splat.render` with the feature channels every
  time (the reference path; differentiable through the rasteriser).
* :class:`WeightCache` calls it once per view with ``return_weights=True`` and keeps the sparse
  compositing weights ``w_i(p) = T_i alpha_i`` (pixel, Gaussian, weight). Because the geometry is
  frozen, a feature image is then the linear map ``F(p) = sum_i w_i(p) f_i``, one ``index_add``
  (differentiable in ``f``), so thousands of training steps and the association's one-hot
  entry channels cost a scatter instead of a rasterisation. Weights below ``min_weight`` are
  dropped to bound memory (the silhouette keeps the full sum); ``tests/memory`` compares the
  two paths.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch
from tqdm import tqdm

from pipeline.memory.data import GaussianScene, View

#: (view, features [N, C]) -> (features [H, W, C] (alpha-weighted sums), alpha [H, W])
RenderFn = Callable[[View, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


def _camera(view: View):
    from pipeline.splat import Camera

    return Camera(viewmat=view.viewmat, K=torch.as_tensor(view.intr.K, dtype=torch.float32),
                  width=view.intr.width, height=view.intr.height)


class FeatureRenderer:
    """Reference path: rasterises the feature channels of a frozen :class:`GaussianScene` per call."""

    def __init__(self, gs: GaussianScene, backend: str = "auto"):
        self.gs, self.backend = gs, backend

    def __call__(self, view: View, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        from pipeline.splat import render

        gs = self.gs
        out = render(gs.means, gs.rgb, gs.radius, gs.opacity, _camera(view), features=features, backend=self.backend)
        return out.features, out.alpha


@dataclass
class ViewWeights:
    pixel: torch.Tensor    # [M] int32 raster index v * W + u
    gaussian: torch.Tensor  # [M] int32 Gaussian index
    weight: torch.Tensor   # [M] float32 compositing weight T_i alpha_i
    alpha: torch.Tensor    # [H, W] float32 full silhouette (before dropping small weights)
    indptr: torch.Tensor   # [H * W + 1] int64: the rows of pixel p are indptr[p]:indptr[p + 1] (rows grouped by pixel)

    @property
    def nbytes(self) -> int:
        return sum(t.element_size() * t.numel() for t in (self.pixel, self.gaussian, self.weight, self.alpha, self.indptr))


def view_weights(gs: GaussianScene, view: View, backend: str = "auto", min_weight: float = 0.0) -> ViewWeights:
    """Sparse compositing weights of one view (weights <= ``min_weight`` dropped, alpha kept whole)."""
    from pipeline.splat import render

    with torch.no_grad():
        out = render(gs.means, gs.rgb, gs.radius, gs.opacity, _camera(view), backend=backend, return_weights=True)
    pw = out.weights
    alpha = out.alpha.detach().float()
    P = pw.height * pw.width
    if pw.pixel.device.type == "cpu":
        from pipeline.memory.sparse import compact_rows

        rows = compact_rows(pw.pixel, pw.gaussian, pw.weight, min_weight, P)
        if rows is None:                                      # (the torch backend emits rows tile by tile)
            pw = pw.sorted()
            rows = compact_rows(pw.pixel, pw.gaussian, pw.weight, min_weight, P)
        return ViewWeights(*rows[:3], alpha, rows[3])
    pw = pw.sorted()
    keep = pw.weight > min_weight
    pixel = pw.pixel[keep]
    indptr = torch.cat([torch.zeros(1, dtype=torch.int64, device=pixel.device), torch.cumsum(torch.bincount(pixel, minlength=P), 0)])
    return ViewWeights(pixel.to(torch.int32).cpu(), pw.gaussian[keep].to(torch.int32).cpu(), pw.weight[keep].float().cpu(),
                       alpha.cpu(), indptr.cpu())


class WeightCache:
    """Sparse compositing weights of every view, rendered once through :func:`pipeline.splat.render`.

    A view that is not cached (e.g. an association-only view) is rendered on demand and kept
    only until another uncached view is asked for, so streaming over many views costs one
    view's weights in memory and one rasterisation per view.
    """

    def __init__(self, gs: GaussianScene, views: list[View], backend: str = "auto", min_weight: float = 0.0,
                 progress: bool = False):
        self.n = gs.n
        self._gs, self._backend, self._min_weight = gs, backend, min_weight
        self._index: dict[int, int] = {}
        self._streamed: tuple[View, ViewWeights] | None = None
        self.weights: list[ViewWeights] = []
        #: [N] total compositing weight of every Gaussian over the cached views (0 = never seen)
        self.seen_weight = torch.zeros(gs.n)
        for i, view in enumerate(tqdm(views, desc="memory: view weights", disable=not progress, leave=False)):
            self.weights.append(view_weights(gs, view, backend, min_weight))
            self._index[id(view)] = i
            self.seen_weight.index_add_(0, self.weights[-1].gaussian.long(), self.weights[-1].weight)

    @property
    def nbytes(self) -> int:
        return sum(w.nbytes for w in self.weights)

    def get(self, view: View) -> ViewWeights:
        i = self._index.get(id(view))
        if i is not None:
            return self.weights[i]
        if self._streamed is None or self._streamed[0] is not view:
            self._streamed = (view, view_weights(self._gs, view, self._backend, self._min_weight))
        return self._streamed[1]

    def __call__(self, view: View, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """features [N, C] -> (rendered features [H, W, C], alpha [H, W]); differentiable in features.

        On CPU the compiled kernels of :func:`pipeline.memory.sparse.splat_rows` (per-pixel
        sums forward, a row-ordered scatter backward); elsewhere :meth:`splat_reference`.
        """
        w = self.get(view)
        h, wd = w.alpha.shape
        if features.device.type == "cpu" and features.dtype in (torch.float32, torch.float64):
            from pipeline.memory.sparse import splat_rows

            img = splat_rows(features, w.pixel, w.gaussian, w.weight, w.indptr)              # [H * W, C]
        else:
            img = self.splat_reference(w, features)
        return img.view(h, wd, features.shape[1]), w.alpha

    @staticmethod
    def splat_reference(w: ViewWeights, features: torch.Tensor) -> torch.Tensor:
        """The plain-torch splat [H * W, C]: gather, weight, ``index_add`` by pixel (autograd backward)."""
        h, wd = w.alpha.shape
        vals = features[w.gaussian.long().to(features.device)] * w.weight[:, None].to(features)   # [M, C]
        out = torch.zeros(h * wd, features.shape[1], dtype=features.dtype, device=features.device)
        return out.index_add(0, w.pixel.long().to(features.device), vals)

    def label_channels(self, view: View, labels: torch.Tensor, num_labels: int) -> torch.Tensor:
        """One-hot label channels [H, W, num_labels] of per-Gaussian labels [N] (-1 ignored), no [N, K] tensor."""
        w = self.get(view)
        h, wd = w.alpha.shape
        lab = labels.long()[w.gaussian.long()]
        keep = lab >= 0
        out = torch.zeros(h * wd * num_labels).index_add_(0, w.pixel.long()[keep] * num_labels + lab[keep],
                                                          w.weight[keep])
        return out.view(h, wd, num_labels)

    def label_pairs(self, view: View, labels: torch.Tensor, num_labels: int, threshold: float
                    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(pixel [S], label [S]) int64 pairs where label channel > ``threshold``, without the [H, W, K] image.

        Same numbers as ``label_channels(view, labels, num_labels).reshape(-1, K) > threshold``
        (its nonzero pairs, ascending by pixel then label), but the weights are summed per (pixel,
        label), so the cost follows the number of weight records, not pixels x labels. On CPU the
        compiled :func:`pipeline.memory.sparse.label_pairs`; elsewhere :meth:`label_pairs_reference`.
        """
        w = self.get(view)
        if labels.device.type == "cpu":
            from pipeline.memory.sparse import label_pairs

            return label_pairs(w.indptr, w.gaussian, w.weight, labels, threshold)
        return self.label_pairs_reference(w, labels, num_labels, threshold)

    @staticmethod
    def label_pairs_reference(w: ViewWeights, labels: torch.Tensor, num_labels: int, threshold: float
                              ) -> tuple[torch.Tensor, torch.Tensor]:
        """The plain-torch pairs: ``torch.unique`` over (pixel, label) keys and an ``index_add`` of the weights."""
        lab = labels.long().cpu()[w.gaussian.long()]
        keep = lab >= 0
        key = w.pixel.long()[keep] * num_labels + lab[keep]
        uniq, inv = torch.unique(key, return_inverse=True)
        sums = torch.zeros(len(uniq)).index_add_(0, inv, w.weight[keep])
        hit = uniq[sums > threshold]
        return hit // num_labels, hit % num_labels


def normalised_by_alpha(feat: torch.Tensor, alpha: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Rendered features [..., C] divided by the silhouette [...]: the weighted mean of the contributors."""
    return feat / alpha.clamp_min(eps)[..., None]
