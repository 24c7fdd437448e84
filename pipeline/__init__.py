"""LagMemo memory pipeline: language 3D Gaussian Splatting memory for multi-goal navigation."""

__version__ = "0.1.0"
