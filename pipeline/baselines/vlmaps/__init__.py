"""VLMaps baseline: a top-down grid of fused vision-language features and its heat-map query.

Public API: :func:`build_grid` (fusion), :class:`VLMapIndex` (``from_artifact(art).query(embedding, top_k)``).
"""

from pipeline.baselines.vlmaps.build import FrameObs, GridAccumulator, VLMapGrid, build_grid, grid_extent
from pipeline.baselines.vlmaps.query import VLMapIndex

__all__ = ["FrameObs", "GridAccumulator", "VLMapGrid", "VLMapIndex", "build_grid", "grid_extent"]
