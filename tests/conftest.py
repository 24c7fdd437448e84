"""``pipeline`` must be imported before torch, NumPy or numba so that its numerics pins
(pipeline/numerics.py) take effect. Plugins load before any conftest (zarr's pytest plugin imports NumPy),
so pyproject's addopts load ``pipeline`` as a plugin (``-p pipeline``); this import covers a run that
overrides addopts. tests/foundation/test_numerics.py checks the pins are in effect in the test process."""

import pipeline  # noqa: F401
