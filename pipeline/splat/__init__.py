"""Geometry memory: isotropic Gaussian rasterisers (dense reference, tiled torch, gsplat CUDA) and mapping.

Public rasteriser API: :func:`render`, :class:`Camera`, :class:`RenderOutput`, :class:`PixelWeights`,
:func:`splat_labels`, :func:`project_gaussians`. See :mod:`pipeline.splat.rasterize` for the exact semantics.
"""

from pipeline.splat.rasterize import (BACKENDS, Camera, PixelWeights, Projected, RenderOutput,
                                      project_gaussians, render, select_backend, splat_labels)

__all__ = ["BACKENDS", "Camera", "PixelWeights", "Projected", "RenderOutput", "project_gaussians", "render",
           "select_backend", "splat_labels"]
