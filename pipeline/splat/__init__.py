"""Geometry memory: isotropic Gaussian rasterisers (dense reference, tiled torch, compiled numba CPU,
gsplat CUDA) and mapping.

Public rasteriser API: :func:`render`, :class:`Camera`, :class:`RenderOutput`, :class:`PixelWeights`,
:func:`splat_labels`, :func:`project_gaussians`. Types and projection live in :mod:`pipeline.splat.core`,
the dispatcher and the exact semantics in :mod:`pipeline.splat.rasterize`.
"""

from pipeline.splat.core import Camera, PixelWeights, Projected, RenderOutput, project_gaussians, splat_labels
from pipeline.splat.rasterize import BACKENDS, render, select_backend

__all__ = ["BACKENDS", "Camera", "PixelWeights", "Projected", "RenderOutput", "project_gaussians", "render",
           "select_backend", "splat_labels"]
