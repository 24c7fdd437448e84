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
NUMBA_DISABLE_INTEL_SVML 1           numba's math through glibc's libm, never Intel's SVML (default:
                                     SVML whenever an ``icc_rt`` package is installed)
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
it, NumPy's enabled dispatch targets, numba's target and whether it uses SVML, the pinned variables, library
versions, the C library, the machine architecture and the CPU's :func:`isa_class`). It enters every stage key
(``pipeline/runner.py``), so artifacts computed under different numerics never serve each other: a shared
cache on a cluster of mixed CPUs is safe, and a machine whose numerics differ recomputes instead of reusing.

What the pins cannot reach, hence the ISA class (CPU vendor / highest x86-64 level, e.g.
``AuthenticAMD/x86-64-v3``) in the fingerprint: MKL honours ``MKL_CBWR=AVX2`` on Intel CPUs only (on other
CPUs it runs its AUTO branch, chosen by the CPU), and Open3D's ray caster (Embree, the explore stage's
sensor) divides by way of the approximate reciprocal instruction (``rcpps``), whose last bits differ
between CPU vendors. Same class, same kernels; another class never shares artifacts. Not pinned either:
glibc's libm (``exp``/``log``/``pow``/``sin`` of NumPy at the pinned level and of numba; its version is in
the fingerprint), GPU kernels, and the thread count (``runtime.torch_threads``; the numba kernels and torch's
deterministic mode make 1 and 2 threads give the same bytes, tested in tests/test_end_to_end.py).
``python -m pipeline.numerics_probe`` digests each of these kernels on fixed inputs, to compare two machines.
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
    # SVML (Intel's vector math, used by numba only when an icc_rt package is installed) would replace
    # glibc's exp/log/sin in vectorised loops with other roundings
    "NUMBA_DISABLE_INTEL_SVML": "1",
    # NumPy's bundled OpenBLAS (matmul in the query indexes) picks its kernels by CPU too
    "OPENBLAS_CORETYPE": "Haswell",
}

#: every variable that changes numerics (recorded in the fingerprint whether pinned or set by the user)
NUMERICS_VARS = tuple(X86_PINS)


def _is_x86() -> bool:
    return platform.machine().lower() in ("x86_64", "amd64", "x86-64")


#: x86-64 micro-architecture levels (the psABI's): each level's /proc/cpuinfo flags on top of the level below
#: (``pni`` is SSE3, ``abm`` LZCNT; x86-64 itself, v1, is every x86-64 CPU)
X86_LEVELS = (
    ("x86-64-v2", frozenset({"cx16", "lahf_lm", "popcnt", "pni", "sse4_1", "sse4_2", "ssse3"})),
    ("x86-64-v3", frozenset({"avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave"})),
    ("x86-64-v4", frozenset({"avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"})),
)
#: aarch64 "CPU implementer" codes of /proc/cpuinfo -> vendor (others are kept as their code)
ARM_IMPLEMENTERS = {"0x41": "ARM", "0x42": "Broadcom", "0x43": "Cavium", "0x46": "Fujitsu", "0x48": "HiSilicon",
                    "0x4e": "NVIDIA", "0x50": "AppliedMicro", "0x51": "Qualcomm", "0x61": "Apple", "0xc0": "Ampere"}
#: aarch64 features that change which kernels NumPy / torch dispatch to (part of the class when present)
ARM_DISPATCH_FEATURES = ("sve", "sve2")


def _cpuinfo_text() -> str | None:
    """/proc/cpuinfo (Linux), or None where it cannot be read."""
    try:
        with open("/proc/cpuinfo") as f:
            return f.read()
    except OSError:
        return None


def _cpuinfo_fields(text: str) -> dict[str, str]:
    """The first processor's ``key : value`` lines of a /proc/cpuinfo text (keys lower-case)."""
    out: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            if out:                      # the blank line after the first processor's block
                break
            continue
        if ":" in line:
            k, v = line.split(":", 1)
            out.setdefault(k.strip().lower(), v.strip())
    return out


def x86_level(flags: set[str]) -> str:
    """The highest x86-64 level whose flags (and every lower level's) are all in ``flags``."""
    level, need = "x86-64", set()
    for name, adds in X86_LEVELS:
        need |= adds
        if not need <= flags:
            break
        level = name
    return level


def parse_cpuinfo(text: str | None, machine: str) -> dict:
    """CPU ``vendor``, ``model``, ``flags`` (set, or None) and ``isa_class`` from a /proc/cpuinfo text.

    ``machine`` is :func:`platform.machine`. x86-64: class ``<vendor_id>/<highest level>``, e.g.
    ``GenuineIntel/x86-64-v4`` (AVX-512 F/BW/CD/DQ/VL), ``AuthenticAMD/x86-64-v3`` (AVX2, FMA, BMI2, ...).
    aarch64: ``<implementer>/aarch64`` plus ``+sve`` / ``+sve2`` when present. No text: vendor ``unknown``.
    """
    machine = machine.lower()
    arch = "x86-64" if machine in ("x86_64", "amd64", "x86-64") else machine
    f = _cpuinfo_fields(text or "")
    if arch == "x86-64":
        flags = set(f["flags"].split()) if "flags" in f else None
        vendor = f.get("vendor_id", "unknown")
        model = f.get("model name", "unknown")
        level = x86_level(flags) if flags is not None else "x86-64-unknown"
        return {"vendor": vendor, "model": model, "flags": flags, "isa_class": f"{vendor}/{level}"}
    if arch in ("aarch64", "arm64"):
        flags = set(f["features"].split()) if "features" in f else None
        code = f.get("cpu implementer", "").lower()
        vendor = ARM_IMPLEMENTERS.get(code, code or "unknown")
        model = f.get("model name") or (f"part {f['cpu part']}" if "cpu part" in f else "unknown")
        ext = "".join(f"+{x}" for x in ARM_DISPATCH_FEATURES if flags and x in flags)
        return {"vendor": vendor, "model": model, "flags": flags, "isa_class": f"{vendor}/aarch64{ext}"}
    return {"vendor": "unknown", "model": "unknown", "flags": None, "isa_class": f"unknown/{arch}"}


@functools.lru_cache(maxsize=1)
def cpu_info() -> dict:
    """This machine's :func:`parse_cpuinfo` (read once per process)."""
    return parse_cpuinfo(_cpuinfo_text(), platform.machine())


def isa_class() -> str:
    """This CPU's vendor and instruction-set level, e.g. ``AuthenticAMD/x86-64-v3`` (:func:`parse_cpuinfo`):
    what decides the kernels the pins cannot reach (module doc). Part of :func:`fingerprint`."""
    return cpu_info()["isa_class"]


def cpu_summary() -> dict:
    """The CPU in one small record (model, vendor, ISA class), for references and probe files."""
    c = cpu_info()
    return {"model": c["model"], "vendor": c["vendor"], "isa_class": c["isa_class"]}


def _cpu_flags() -> set[str] | None:
    """The CPU's feature flags from /proc/cpuinfo (Linux), or None where they cannot be read."""
    return cpu_info()["flags"]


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
        "isa_class": isa_class(),
        "libc": " ".join(platform.libc_ver()).strip() or "unknown",
        "env": {k: os.environ[k] for k in NUMERICS_VARS if k in os.environ},
        "numpy": np.__version__,
    }
    try:    # the explore stage's ray caster (Embree inside); its version without importing it
        from importlib.metadata import PackageNotFoundError, version

        out["open3d"] = version("open3d")
    except PackageNotFoundError:
        pass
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
    out["numba_svml"] = bool(getattr(nconfig, "USING_SVML", False))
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
    if held("NUMBA_DISABLE_INTEL_SVML") and fp.get("numba_svml"):
        bad.append("numba uses Intel's SVML (import pipeline before numba)")
    over = sorted(set(p.get("NPY_DISABLE_CPU_FEATURES", "").split()) & set(fp.get("numpy_dispatch", [])))
    if held("NPY_DISABLE_CPU_FEATURES") and over:
        bad.append(f"NumPy dispatches {' '.join(over)} (import pipeline before numpy)")
    other = [b for b in fp.get("blas", []) if b.split()[-1].lower() != p.get("OPENBLAS_CORETYPE", "").lower()]
    if held("OPENBLAS_CORETYPE") and other:
        bad.append(f"NumPy's BLAS runs {', '.join(other)} (import pipeline before numpy)")
    return bad
