"""Imported by pytest before any test module: ``pipeline`` first, so that its numerics pins
(pipeline/numerics.py) are set before a test module imports torch, NumPy or numba."""

import pipeline  # noqa: F401
