"""LagMemo memory pipeline: language 3D Gaussian Splatting memory for multi-goal navigation."""

import os

# torch's OpenMP workers (libgomp) busy-wait after every parallel op for GOMP's default spin count,
# on the cores the numba rasteriser's threads then need: on 2 cores, 150 mapping frames of the demo
# house took 20.5-21.3 s with the default and 15.8-15.9 s with 10 000 spins (0: 22 s, torch ops
# pay the wake-ups; docs/reconstruction.md "Threads"). libgomp reads it when torch is first
# imported, so it is set here, before any torch import, and only if the user has not set it.
os.environ.setdefault("GOMP_SPINCOUNT", "10000")

# One instruction-set level for torch, oneDNN, MKL, NumPy and numba (x86-64-v3: AVX2 / FMA), so that one config
# gives one result on every machine (pipeline/numerics.py). They read these variables once, at
# import, so this runs before any of them is imported; a variable the user has set is kept, and
# LAGMEMO_NUMERICS=native pins nothing. The numerics in effect enter every artifact key.
from pipeline.numerics import pin_environment as _pin_environment  # noqa: E402

_pin_environment()

__version__ = "0.1.0"
