"""CPU-independent numerics: one instruction-set level for every library that dispatches by CPU, and a
fingerprint of the numerics that enters every artifact key.

Why: torch (ATen), oneDNN, MKL, NumPy and numba pick their kernels from the CPU they run on (AVX-512 on one
machine, AVX2 on another), and the kernels round differently; optimisation loops (mapping, feature learning,
k-means) turn last-bit differences into other Gaussians, other codebooks and other goals. Without pins, one
commit and config gave LagMemo 63.3 % on the demo house on an AVX2-only AMD EPYC and 55.0 % on a machine with
wider kernels, while VLMaps (no optimisation loop) matched to the goal.

:func:`pin_environment` runs in ``pipeline/__init__.py`` before torch, NumPy or numba is imported (they read
these variables once, at import or on their first kernel) and sets, only where the user has not set them:

======================  ===========  =============================================================
variable                x86-64 pin   what it pins
======================  ===========  =============================================================
ATEN_CPU_CAPABILITY     avx2         torch's CPU kernels (default: the best the CPU has, e.g. avx512)
ONEDNN_MAX_CPU_ISA      AVX2         oneDNN (torch's convolutions; tinyvlm's image tower)
MKL_CBWR                AVX2         MKL's conditional numerical reproducibility (torch's BLAS)
NPY_DISABLE_CPU_FEATURES X86_V4 ...  NumPy's runtime dispatch above x86-64-v3 (AVX-512 SVML exp/log)
NUMBA_CPU_NAME          x86-64-v3    numba's code generation target (default: the host CPU)
NUMBA_CPU_FEATURES      "" (empty)   ... with exactly that level's features (default: the host's)
OPENBLAS_CORETYPE       Haswell      NumPy's OpenBLAS kernels (default: by CPU, e.g. SkylakeX)
======================  ===========  =============================================================

x86-64-v3 (AVX2, FMA, BMI2; every x86 server since 2013-2015) is the common level: a CPU whose flags show no
AVX2 / FMA could not run the pinned kernels, so it gets no pins (its fingerprint keeps its artifacts apart). Other
architectures (aarch64) get no pins; their ``machine`` in the fingerprint keeps their artifacts apart.

Overrides: set any variable yourself (it is never overwritten), or ``LAGMEMO_NUMERICS=native`` to pin nothing
(fastest kernels of each machine, results that depend on it). Hydra config cannot do this: the variables must
be set before torch is imported, i.e. before any config is composed. Subprocesses (joblib / submitit local
jobs, ``make evaluate``'s multirun) inherit the environment; SLURM jobs inherit it through sbatch's default
``--export=ALL`` and set it again when they import ``pipeline``.

:func:`fingerprint` reports the numerics a process actually runs with (torch's capability as torch reports
it, NumPy's enabled dispatch targets, numba's target, the pinned variables, library versions, the machine
architecture). It enters every stage key (``pipeline/runner.py``), so artifacts computed under different
numerics never serve each other: a shared cache on a cluster of mixed CPUs is safe, and a machine whose
numerics differ recomputes instead of reusing.

What it does not pin: glibc's libm picks FMA variants of exp/log/pow by CPU (these agree to the last bit in
almost all cases), GPU kernels, and the thread count (``runtime.torch_threads``; the numba kernels and torch's
deterministic mode make 1 and 2 threads give the same bytes, tested in tests/test_end_to_end.py).
"""

from __future__ import annotations

import functools
import os
import platform

#: set LAGMEMO_NUMERICS=native to pin nothing
MODE_VAR = "LAGMEMO_NUMERICS"

#: x86-64 pins (x86-64-v3 level); every value can be overridden by setting the variable
X86_PINS = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "MKL_CBWR": "AVX2",
    # NumPy 2.4's dispatch targets above x86-64-v3 (numpy is pinned in requirements.txt; older NumPy names
    # them AVX512F / AVX512_SKX / ... and warns about these names)
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "NUMBA_CPU_NAME": "x86-64-v3",
    "NUMBA_CPU_FEATURES": "",
    # NumPy's bundled OpenBLAS (matmul in the query indexes) picks its kernels by CPU too
    "OPENBLAS_CORETYPE": "Haswell",
}

#: every variable that changes numerics (recorded in the fingerprint whether pinned or set by the user)
NUMERICS_VARS = tuple(X86_PINS)


def _is_x86() -> bool:
    return platform.machine().lower() in ("x86_64", "amd64", "x86-64")


def _cpu_flags() -> set[str] | None:
    """The CPU's feature flags from /proc/cpuinfo (Linux), or None where they cannot be read."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        return None
    return None


def pins() -> dict[str, str]:
    """The pins this process applies: empty in ``native`` mode, off x86-64, and on an x86-64 CPU whose flags
    show no AVX2 / FMA (the pinned x86-64-v3 kernels would not run there; its fingerprint keeps it apart)."""
    if os.environ.get(MODE_VAR, "pinned").strip().lower() == "native" or not _is_x86():
        return {}
    flags = _cpu_flags()
    if flags is not None and not {"avx2", "fma"} <= flags:
        return {}
    return dict(X86_PINS)


def pin_environment() -> dict[str, str]:
    """Set every pin the user has not set (``os.environ.setdefault``); returns the pins applied."""
    p = pins()
    for k, v in p.items():
        os.environ.setdefault(k, v)
    return p


def fingerprint() -> dict:
    """The numerics of this process, as the libraries report them (JSON-serialisable, stable across runs).
    Cached per value of the numerics variables (the libraries read them once anyway)."""
    import copy

    return copy.deepcopy(_fingerprint(tuple(os.environ.get(k) for k in (MODE_VAR, *NUMERICS_VARS))))


@functools.lru_cache(maxsize=8)
def _fingerprint(_env: tuple) -> dict:
    import sys

    import numpy as np

    out: dict = {
        "mode": os.environ.get(MODE_VAR, "pinned").strip().lower() or "pinned",
        "machine": platform.machine().lower(),
        "env": {k: os.environ[k] for k in NUMERICS_VARS if k in os.environ},
        "numpy": np.__version__,
    }
    try:
        from numpy._core import _multiarray_umath as mu
    except ImportError:   # numpy < 2
        from numpy.core import _multiarray_umath as mu  # type: ignore[no-redef]
    out["numpy_dispatch"] = sorted(f for f in getattr(mu, "__cpu_dispatch__", []) if mu.__cpu_features__.get(f))
    try:
        from threadpoolctl import threadpool_info

        # NumPy's own BLAS only (loaded with NumPy): libraries loaded later (SciPy's OpenBLAS) would make the
        # fingerprint, hence the keys, depend on what a process happened to import before
        libs = os.path.join(os.path.dirname(os.path.dirname(os.path.realpath(np.__file__))), "numpy.libs")
        out["blas"] = sorted(f"{i.get('internal_api')} {i.get('version')} {i.get('architecture')}"
                             for i in threadpool_info() if i.get("user_api") == "blas"
                             and os.path.dirname(os.path.realpath(str(i.get("filepath", "")))) == libs)
    except ImportError:
        pass
    torch = sys.modules.get("torch")
    if torch is None:
        import torch
    out["torch"] = torch.__version__
    out["torch_cpu_capability"] = str(torch.backends.cpu.get_cpu_capability())
    try:
        import llvmlite
        import numba
        from numba.core import config as nconfig
    except ImportError:
        return out
    out["numba"] = numba.__version__
    out["llvmlite"] = llvmlite.__version__
    if nconfig.CPU_NAME is None or nconfig.CPU_FEATURES is None:
        import llvmlite.binding as ll

        out["numba_cpu"] = nconfig.CPU_NAME or ll.get_host_cpu_name()
        out["numba_features"] = nconfig.CPU_FEATURES if nconfig.CPU_FEATURES is not None \
            else ll.get_host_cpu_features().flatten()
    else:
        out["numba_cpu"], out["numba_features"] = nconfig.CPU_NAME, nconfig.CPU_FEATURES
    return out


def late_pins() -> list[str]:
    """Pinned variables a library did not honour because it was imported before ``pipeline`` (empty = fine)."""
    p = pins()
    if not p:
        return []
    fp = fingerprint()

    def held(var: str) -> bool:   # pinned by us, not overridden by the user
        return var in p and os.environ.get(var) == p[var]

    bad = []
    if held("ATEN_CPU_CAPABILITY") and fp["torch_cpu_capability"].lower() not in (p["ATEN_CPU_CAPABILITY"], "default"):
        bad.append(f"torch runs {fp['torch_cpu_capability']} (import pipeline before torch)")
    if held("NUMBA_CPU_NAME") and fp.get("numba_cpu", p["NUMBA_CPU_NAME"]) != p["NUMBA_CPU_NAME"]:
        bad.append(f"numba targets {fp['numba_cpu']} (import pipeline before numba)")
    over = sorted(set(p.get("NPY_DISABLE_CPU_FEATURES", "").split()) & set(fp.get("numpy_dispatch", [])))
    if held("NPY_DISABLE_CPU_FEATURES") and over:
        bad.append(f"NumPy dispatches {' '.join(over)} (import pipeline before numpy)")
    other = [b for b in fp.get("blas", []) if b.split()[-1].lower() != p.get("OPENBLAS_CORETYPE", "").lower()]
    if held("OPENBLAS_CORETYPE") and other:
        bad.append(f"NumPy's BLAS runs {', '.join(other)} (import pipeline before numpy)")
    return bad
