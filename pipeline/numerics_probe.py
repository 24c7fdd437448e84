"""Digest of every CPU-dependent kernel on fixed inputs: which kernel gives other bytes on another machine?

    python -m pipeline.numerics_probe                          # print one sha256 per kernel (make numerics-probe)
    python -m pipeline.numerics_probe --out here.json          # ... and write them, with the CPU and numerics
    python -m pipeline.numerics_probe --compare there.json     # run here, say per kernel MATCH / DIFFER
    python -m pipeline.numerics_probe --compare a.json b.json  # compare two probe files, run nothing

Each kernel group runs the code the stages run, on seeded inputs, and digests every output array
(sha256 of dtype, shape and bytes), so two machines whose stage outputs differ (``make check-repro``)
can be bisected down to a kernel: run ``--out`` on both, then ``--compare``. The groups, upstream first:

=================  ============================================================================
``render.*``       the explore stage's sensor (:class:`pipeline.world.render.Renderer`, tiny house):
                   Open3D / Embree ray casting (``raycast``: hit distance, triangle, normal),
                   the NumPy texture and shading of the hits (``shading``), whole frames (``frame``)
``splat.*``        the numba rasteriser (:mod:`pipeline.splat.numba_backend`): forward, backward,
                   per-pixel weights; ``splat.sparse.*`` the memory stage's sparse numba kernels
                   (:mod:`pipeline.memory.sparse`)
``numba.math.*``   exp, log, sin, cos, atan2, pow, sqrt inside one njit loop (glibc's libm / LLVM)
``numpy.*``        ufuncs exp, log, sin, cos, power, tanh in float32 and float64 (NumPy's SIMD
                   dispatch or libm), a float32 sum, a quicksort argsort with ties
``openblas.*``     ``np.matmul`` float32 / float64 (NumPy's OpenBLAS)
``torch.*``        CPU matmul (MKL), conv2d (oneDNN), softmax and exp (ATen's vector kernels)
=================  ============================================================================

Threads: every library runs ``--threads`` threads (default 1), so that two machines with other core
counts compare their arithmetic, not their work split. ``import pipeline`` (this module's package) has
applied the numerics pins before any library loaded, as in a pipeline run. The first run on a machine
compiles the numba kernels that are not in their cache yet (``make warmup`` fills it).
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import math
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

#: probe file layout version (bumped when kernels or inputs change: digests of other versions do not compare)
PROBE_VERSION = 1
#: seed of every input
SEED = 0
#: elements of the ufunc / numba-math inputs
N_ELEMENTS = 1 << 16
#: the rendered house (conf/scene/tiny.yaml's shape; the default camera, 160x120) and the views of it
HOUSE = {"n_rooms": 2, "area_m2": 30.0, "aspect_max": 1.4, "wall_objects_per_room": 1}
RENDER_YAWS_DEG = (0.0, 90.0, 180.0, 270.0)
#: Gaussians of the rasteriser group, its image (pixels) and field of view; the sparse kernels' weight floor,
#: label count and silhouette threshold
N_GAUSSIANS = 2000
SPLAT_SIZE = (64, 48)
SPLAT_HFOV_DEG = 90.0
SPARSE_MIN_WEIGHT = 1e-3
SPARSE_LABELS = 6
SPARSE_THRESHOLD = 0.05
#: matrix / convolution sizes of the BLAS and torch groups
MATMUL_N = 256
CONV_INPUT = (2, 16, 32, 32)    # batch, channels, height, width
CONV_WEIGHT = (32, 16, 3, 3)
SOFTMAX_SHAPE = (256, 1000)
#: the x86 flags shown in the CPU summary (those that select a kernel somewhere)
SUMMARY_FLAGS = ("sse4_2", "avx", "avx2", "fma", "bmi2", "f16c", "avx512f", "avx512bw", "avx512cd", "avx512dq",
                 "avx512vl", "avx512_vnni", "avx512_bf16", "avx512_fp16", "amx_tile", "sve", "sve2", "asimd")


def digest(a) -> str:
    """sha256 hex of an array's dtype, shape and bytes (torch tensors through NumPy)."""
    if hasattr(a, "detach"):
        a = a.detach().cpu().numpy()
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()


# --------------------------------------------------------------------------------------------- kernel groups

def _render() -> dict:
    """Rays from the centre of the first room, four headings: raw hits, shading of the hits, frames."""
    from pipeline.camera import pixel_rays
    from pipeline.world.agent import AgentState
    from pipeline.world.config import SceneConfig
    from pipeline.world.house import generate_house
    from pipeline.world.render import Renderer, camera_intrinsics, texture_factor

    sc = SceneConfig(name="probe", seed=SEED, **HOUSE)
    house = generate_house(sc)
    r = Renderer.from_house(house)
    intr = camera_intrinsics(sc.camera)
    x, z = house.rooms[0].center
    poses = [AgentState(float(x), float(z), yaw, 0.0).c2w(sc.camera.height_m) for yaw in RENDER_YAWS_DEG]
    rays = pixel_rays(intr).reshape(-1, 3)
    dirs = np.concatenate([rays @ c2w[:3, :3].T for c2w in poses])               # [P*HW, 3]
    origins = np.concatenate([np.broadcast_to(c2w[:3, 3], rays.shape) for c2w in poses])
    hit = r.cast(origins, dirs)
    ok = np.isfinite(hit["t"])
    prim = hit["prim"][ok]
    p = origins[ok] + dirs[ok] * hit["t"][ok, None]
    shade = texture_factor(r.tri_texture[prim], p, hit["normal"][ok], r.tri_phase[prim])
    frames = [r.render(c2w, intr, (sc.camera.depth_min, sc.camera.depth_max)) for c2w in poses]
    return {"render.raycast.t": hit["t"].astype(np.float32), "render.raycast.prim": np.where(ok, hit["prim"], -1),
            "render.raycast.normal": hit["normal"].astype(np.float32), "render.shading": shade,
            "render.frame.rgb": np.stack([f.rgb for f in frames]),
            "render.frame.depth": np.stack([f.depth for f in frames]),
            "render.frame.instance": np.stack([f.instance for f in frames])}


def _splat_inputs():
    import torch

    from pipeline.camera import Intrinsics
    from pipeline.splat import Camera

    g = torch.Generator().manual_seed(SEED)
    n = N_GAUSSIANS
    means = torch.cat([(torch.rand(n, 2, generator=g) - 0.5) * 2.0, 1.0 + 2.0 * torch.rand(n, 1, generator=g)], 1)
    rgb = torch.rand(n, 3, generator=g)
    radius = 0.01 + 0.05 * torch.rand(n, generator=g)
    opacity = 0.05 + 0.9 * torch.rand(n, generator=g)
    feats = torch.rand(n, 6, generator=g)
    cam = Camera.from_c2w(np.eye(4), Intrinsics.from_hfov(SPLAT_SIZE[0], SPLAT_SIZE[1], SPLAT_HFOV_DEG))
    return g, (means, rgb, radius, opacity, feats), cam


def _splat() -> dict:
    """One render of random Gaussians with features and weights, its backward, then the memory stage's
    sparse kernels on its weights."""
    import torch

    from pipeline.memory import sparse
    from pipeline.splat import render

    g, params, cam = _splat_inputs()
    params = [p.clone().requires_grad_(True) for p in params]
    means, rgb, radius, opacity, feats = params
    out = render(means, rgb, radius, opacity, cam, features=feats, backend="numba", return_weights=True)
    (out.color.square().sum() + out.depth.sum() + out.features.sum() + out.alpha.sum()).backward()
    res = {"splat.forward.color": out.color, "splat.forward.depth": out.depth, "splat.forward.alpha": out.alpha,
           "splat.forward.features": out.features}
    names = ("means", "rgb", "radius", "opacity", "features")
    res.update({f"splat.backward.{k}": p.grad for k, p in zip(names, params)})
    w = out.weights
    res.update({"splat.weights.pixel": w.pixel, "splat.weights.gaussian": w.gaussian, "splat.weights.weight": w.weight})
    rows = sparse.compact_rows(w.pixel, w.gaussian, w.weight, SPARSE_MIN_WEIGHT, cam.width * cam.height)
    if rows is None:
        raise RuntimeError("probe: the rasteriser's weight rows are not grouped by pixel")
    pixel, gaussian, weight, indptr = rows
    f = torch.rand(len(means), 3, generator=g, dtype=torch.float64).requires_grad_(True)
    img = sparse.splat_rows(f, pixel, gaussian, weight, indptr)
    img.square().sum().backward()
    labels = torch.arange(len(means), dtype=torch.int64) % (SPARSE_LABELS + 1) - 1        # -1 = no label
    lp, ll = sparse.label_pairs(indptr, gaussian, weight, labels, SPARSE_THRESHOLD)
    res.update({"splat.sparse.compact_rows": weight, "splat.sparse.splat_rows": img,
                "splat.sparse.splat_rows_backward": f.grad, "splat.sparse.label_pairs": torch.stack([lp, ll])})
    return res


def _math_table(x, y, out):
    """out [7, N] float64: exp, log, sin, cos, atan2, pow, sqrt of x [N] / y [N] (compiled by numba)."""
    for i in range(x.shape[0]):
        out[0, i] = math.exp(x[i])
        out[1, i] = math.log(abs(x[i]) + 1e-300)
        out[2, i] = math.sin(y[i])
        out[3, i] = math.cos(y[i])
        out[4, i] = math.atan2(x[i], y[i])
        out[5, i] = math.pow(abs(y[i]) + 1e-3, x[i] / 16.0)
        out[6, i] = math.sqrt(abs(y[i]))


@functools.lru_cache(maxsize=1)
def _math_kernel():
    """:func:`_math_table` compiled as the pipeline's kernels are (pinned target, no fastmath, no cache)."""
    from numba import njit

    return njit(error_model="numpy")(_math_table)


def _numba_math() -> dict:
    rng = np.random.default_rng(SEED)
    x = rng.uniform(-80.0, 80.0, N_ELEMENTS)
    y = rng.uniform(-1e4, 1e4, N_ELEMENTS)
    out = np.empty((7, N_ELEMENTS))
    _math_kernel()(x, y, out)
    return {f"numba.math.{name}": out[i] for i, name in enumerate(("exp", "log", "sin", "cos", "atan2", "pow", "sqrt"))}


def _numpy() -> dict:
    rng = np.random.default_rng(SEED)
    res = {}
    for dt in (np.float32, np.float64):
        e = rng.uniform(-80.0, 80.0, N_ELEMENTS).astype(dt)
        pos = np.exp(rng.uniform(-60.0, 60.0, N_ELEMENTS)).astype(dt)
        ang = rng.uniform(-1e4, 1e4, N_ELEMENTS).astype(dt)
        base, expo = rng.uniform(0.0, 10.0, N_ELEMENTS).astype(dt), rng.uniform(-5.0, 5.0, N_ELEMENTS).astype(dt)
        t = rng.uniform(-20.0, 20.0, N_ELEMENTS).astype(dt)
        name = np.dtype(dt).name
        res.update({f"numpy.exp.{name}": np.exp(e), f"numpy.log.{name}": np.log(pos), f"numpy.sin.{name}": np.sin(ang),
                    f"numpy.cos.{name}": np.cos(ang), f"numpy.power.{name}": np.power(base, expo),
                    f"numpy.tanh.{name}": np.tanh(t)})
    v = rng.standard_normal(N_ELEMENTS).astype(np.float32)
    res["numpy.sum.float32"] = np.array([v.sum(), (v * v).sum()])
    res["numpy.argsort.quicksort"] = np.argsort(rng.integers(0, 64, N_ELEMENTS), kind="quicksort")
    return res


def _openblas() -> dict:
    rng = np.random.default_rng(SEED)
    res = {}
    for dt in (np.float32, np.float64):
        a = rng.standard_normal((MATMUL_N, MATMUL_N)).astype(dt)
        b = rng.standard_normal((MATMUL_N, MATMUL_N)).astype(dt)
        res[f"openblas.matmul.{np.dtype(dt).name}"] = a @ b
    return res


def _torch() -> dict:
    import torch

    g = torch.Generator().manual_seed(SEED)
    a = torch.randn(MATMUL_N, MATMUL_N, generator=g)
    b = torch.randn(MATMUL_N, MATMUL_N, generator=g)
    x = torch.randn(*CONV_INPUT, generator=g)
    w = torch.randn(*CONV_WEIGHT, generator=g)
    s = torch.randn(*SOFTMAX_SHAPE, generator=g) * 10.0
    e = torch.empty(N_ELEMENTS).uniform_(-80.0, 80.0, generator=g)
    with torch.no_grad():
        return {"torch.matmul": a @ b, "torch.conv2d": torch.nn.functional.conv2d(x, w, padding=1),
                "torch.softmax": torch.softmax(s, dim=-1), "torch.exp": torch.exp(e)}


#: group name -> function returning {kernel name (starting with the group's): array}; upstream (explore) first
GROUPS: dict[str, Callable[[], dict]] = {"render": _render, "splat": _splat, "numba.math": _numba_math,
                                         "numpy": _numpy, "openblas": _openblas, "torch": _torch}


# --------------------------------------------------------------------------------------------- run, compare

def cpu_record() -> dict:
    """Model, vendor, ISA class and the kernel-selecting flags of this CPU."""
    from pipeline.numerics import cpu_info, cpu_summary

    flags = cpu_info()["flags"]
    return {**cpu_summary(), "flags": sorted(f for f in SUMMARY_FLAGS if flags and f in flags)}


def _wanted(name: str, only: tuple[str, ...]) -> bool:
    """Whether group or kernel ``name`` is selected by the prefixes ``only`` (none: everything)."""
    return not only or any(name.startswith(p) or p.startswith(name + ".") for p in only)


def run_probe(threads: int = 1, only: tuple[str, ...] = ()) -> dict:
    """Run every kernel group (``only``: the groups and kernels starting with one of these names) with
    ``threads`` threads in every library; returns the probe record (``kernels``: name -> sha256)."""
    import numba
    import torch
    from threadpoolctl import threadpool_limits

    from pipeline.eval.results import machine
    from pipeline.numerics import fingerprint

    torch.set_num_threads(threads)
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    kernels, seconds = {}, {}
    t_all = time.perf_counter()
    with threadpool_limits(limits=threads):
        for name, fn in GROUPS.items():
            if not _wanted(name, only):
                continue
            t0 = time.perf_counter()
            for k, a in fn().items():
                if not only or any(k.startswith(p) for p in only):
                    kernels[k] = digest(a)
            seconds[name] = round(time.perf_counter() - t0, 3)
    return {"probe_version": PROBE_VERSION, "machine": machine(), "cpu": cpu_record(), "threads": threads,
            "numerics": fingerprint(), "kernels": kernels, "seconds": seconds,
            "total_seconds": round(time.perf_counter() - t_all, 3)}


def compare(a: dict, b: dict) -> tuple[list[str], bool]:
    """Lines comparing two probe records (CPU, numerics, then MATCH / DIFFER per kernel); True when every
    kernel present in both matches and none is missing from either."""
    lines = [f"  A: {a['cpu']['model']} ({a['cpu']['isa_class']}), {a.get('threads')} thread(s)",
             f"  B: {b['cpu']['model']} ({b['cpu']['isa_class']}), {b.get('threads')} thread(s)"]
    if a.get("probe_version") != b.get("probe_version"):
        lines.append(f"  probe versions differ ({a.get('probe_version')} / {b.get('probe_version')}): "
                     "other inputs, the digests cannot match")
    if a.get("threads") != b.get("threads"):
        lines.append("  thread counts differ: a BLAS or reduction may split its work otherwise (--threads)")
    na, nb = a.get("numerics", {}), b.get("numerics", {})
    for k in sorted(set(na) | set(nb)):
        if na.get(k) != nb.get(k):
            lines.append(f"  numerics differ: {k}: A {na.get(k)} / B {nb.get(k)}")
    ok, ndiff = True, 0
    for k in sorted(set(a["kernels"]) | set(b["kernels"])):
        da, db = a["kernels"].get(k), b["kernels"].get(k)
        if da is None or db is None:
            lines.append(f"  {k:<36} missing in {'A' if da is None else 'B'}")
            ok = False
        elif da == db:
            lines.append(f"  {k:<36} MATCH")
        else:
            lines.append(f"  {k:<36} DIFFER")
            ok, ndiff = False, ndiff + 1
    lines.append(f"  {ndiff} of {len(set(a['kernels']) & set(b['kernels']))} kernels differ")
    return lines, ok


def _print_record(rec: dict) -> None:
    c = rec["cpu"]
    print(f"numerics probe: {c['model']} ({c['vendor']}; ISA class {c['isa_class']}), {rec['threads']} thread(s)")
    print(f"  flags: {' '.join(c['flags']) or '-'}")
    print(f"  numerics: {json.dumps(rec['numerics'], sort_keys=True)}")
    for k, v in rec["kernels"].items():
        print(f"  {k:<36} {v[:16]}")
    print(f"  {len(rec['kernels'])} kernels in {rec['total_seconds']:.1f} s "
          f"({', '.join(f'{g} {s:.1f}' for g, s in rec['seconds'].items())})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.numerics_probe",
                                 description="sha256 per CPU-dependent kernel on fixed inputs (make numerics-probe); "
                                             "docs/architecture.md, 'One result on every machine'")
    ap.add_argument("--out", type=Path, help="write the probe record (JSON) here")
    ap.add_argument("--compare", type=Path, nargs="+", metavar="JSON",
                    help="one file: run here and compare with it; two files: compare them, run nothing")
    ap.add_argument("--threads", type=int, default=1, help="threads of every library (default 1)")
    ap.add_argument("--only", nargs="+", default=(), metavar="PREFIX",
                    help="run only the kernels or groups starting with these names (e.g. render numpy.exp)")
    args = ap.parse_args(argv)
    if args.compare and len(args.compare) > 2:
        print("error: --compare takes one or two probe files", file=sys.stderr)
        return 2
    try:
        others = [json.loads(p.read_text()) for p in args.compare or ()]
    except (OSError, json.JSONDecodeError) as e:
        print(f"error: cannot read a probe file: {e}", file=sys.stderr)
        return 2
    if len(others) == 2:
        a, b = others
        print(f"numerics probe: A = {args.compare[0]}, B = {args.compare[1]}")
    else:
        b = run_probe(max(1, args.threads), tuple(args.only))
        _print_record(b)
        if args.out:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(b, indent=1, sort_keys=True) + "\n")
            print(f"wrote {args.out}")
        if not others:
            return 0
        a = others[0]
        if args.only:   # compare only what ran
            a = {**a, "kernels": {k: v for k, v in a["kernels"].items() if k in b["kernels"]}}
        print(f"\ncompared with A = {args.compare[0]} (B = this run)")
    lines, ok = compare(a, b)
    print("\n".join(lines))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
