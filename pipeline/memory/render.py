"""Feature splatting through the project's rasteriser (``pipeline.splat``), geometry frozen.

The memory never rasterises by itself: every feature image (instance
features, quantised features, one-hot entry channels, autoencoder latents)
goes through :func:`pipeline.splat.render` with the frozen means, colours,
radii and opacities, so it composites exactly like the colour the geometry
was fitted to.
"""

from __future__ import annotations

from typing import Callable

import torch

from pipeline.memory.data import GaussianScene, View

#: (view, features [N, C]) -> (features [H, W, C], alpha [H, W])
RenderFn = Callable[[View, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


class FeatureRenderer:
    """Renders per-Gaussian feature channels of a frozen :class:`GaussianScene` into a :class:`View`."""

    def __init__(self, gs: GaussianScene, backend: str = "auto"):
        from pipeline.splat import Camera, render  # the rasteriser package of the geometry engineer

        self._render, self._camera = render, Camera
        self.gs, self.backend = gs, backend

    def camera(self, view: View):
        return self._camera(viewmat=view.viewmat, K=torch.as_tensor(view.intr.K, dtype=torch.float32),
                            width=view.intr.width, height=view.intr.height)

    def __call__(self, view: View, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """features [N, C] -> (rendered features [H, W, C] (alpha-weighted sums), alpha [H, W])."""
        gs = self.gs
        out = self._render(gs.means, gs.rgb, gs.radius, gs.opacity, self.camera(view), features=features,
                           backend=self.backend)
        return out.features, out.alpha


def normalised_by_alpha(feat: torch.Tensor, alpha: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Rendered features [H, W, C] divided by the silhouette [H, W]: the weighted mean of the contributors."""
    return feat / alpha.clamp_min(eps)[..., None]
