"""Rasteriser benchmark: compiled numba and tiled torch backends vs the dense reference (forward + backward, CPU).

Scenes are SplaTAM-like: Gaussians spread over the view frustum at 1-4 m, radius ~ depth / focal
(0.7-1.5 px standard deviation before the 0.3 px^2 dilation), opacity 0.3-0.95. Reported:
forward+backward time of the backends at 160x120 with 20 000 and 100 000 visible Gaussians (targets:
numba >= 10x faster than tiled torch in the same run, >= 20 M pairs/s; torch >= 10x faster than dense),
the throughput in contributing Gaussian-pixel pairs (w > 0) per second, the largest difference to the
dense reference, the tile-size sweeps, the wide-feature (one-hot, C = 200) paths and the numba
first-call cost with a cold and a warm kernel cache (``cache=True``).

Run: ``.venv/bin/python -m benchmarks.bench_raster`` (``--quick`` for a small smoke run).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from pipeline.camera import Intrinsics
from pipeline.splat import Camera, render, splat_labels
from pipeline.studies import bench_results


def _scene(intr: Intrinsics, n: int, seed: int = 0):
    g = np.random.default_rng(seed)
    u = g.uniform(-0.5, intr.width - 0.5, n)
    v = g.uniform(-0.5, intr.height - 0.5, n)
    d = g.uniform(1.0, 4.0, n)
    pts = np.stack([(u - intr.cx) / intr.fx * d, (v - intr.cy) / intr.fy * d, d], 1)
    rad = d / intr.fx * g.uniform(0.7, 1.5, n)
    cols = (pts, g.uniform(0, 1, (n, 3)), rad, g.uniform(0.3, 0.95, n))
    return [torch.tensor(c, dtype=torch.float32) for c in cols]


_CPU: dict = {}   # backend -> median process CPU seconds of forward + backward in the last _time_fwd_bwd
_BEST: dict = {}  # backend -> fastest forward + backward wall seconds in the last _time_fwd_bwd / _time_interleaved


def _one_run(params, cam, backend, **kw):
    ps = [p.clone().requires_grad_(True) for p in params]
    c0, t0 = time.process_time(), time.perf_counter()
    out = render(*ps, cam, backend=backend, **kw)
    t1 = time.perf_counter()
    (out.color.sum() + out.depth.sum() + out.alpha.sum()).backward()
    t2 = time.perf_counter()
    return t1 - t0, t2 - t1, time.process_time() - c0, out


def _time_fwd_bwd(params, cam, backend, repeats, **kw):
    """Median wall seconds of forward, backward over ``repeats`` runs (after one warm-up when repeats > 1);
    the median CPU seconds (all threads) of the same runs go to ``_CPU[backend]``, the fastest run to ``_BEST``."""
    return _time_interleaved(params, cam, (backend,), repeats, **kw)[backend]


def _time_interleaved(params, cam, backends, repeats, **kw):
    """{backend: (median forward s, median backward s, output)} with the backends' runs interleaved
    (one of each per repetition, after one warm-up each when repeats > 1), so that a slow spell of a
    shared machine hits all of them alike; medians of CPU seconds to ``_CPU``, fastest fwd+bwd to ``_BEST``."""
    runs = {b: [] for b in backends}
    out = {}
    for i in range(repeats + (1 if repeats > 1 else 0)):
        for b in backends:
            f, bw, cpu, out[b] = _one_run(params, cam, b, **kw)
            if repeats == 1 or i > 0:
                runs[b].append((f, bw, cpu))
    res = {}
    for b, r in runs.items():
        r = np.array(r)
        _CPU[b] = float(np.median(r[:, 2]))
        _BEST[b] = float((r[:, 0] + r[:, 1]).min())
        res[b] = (float(np.median(r[:, 0])), float(np.median(r[:, 1])), out[b])
    return res


def _pairs(params, cam) -> int:
    with torch.no_grad():
        return int(len(render(*params, cam, backend="numba", return_weights=True).weights.weight))


def _kernel_seconds(params, cam, repeats) -> dict:
    """Median seconds of each numba kernel of one forward + backward, float64 and float32 kernels
    interleaved: the scene set-up (projection, depth order, packing, tile lists), the compositing
    forward and backward, and the gradient reduction with the projection backward."""
    from pipeline.splat import numba32_backend as n32
    from pipeline.splat import numba_backend as nb
    m, rad, op, rgb = (nb._np(x) for x in params[:1] + params[2:4] + params[1:2])
    feat = np.empty((m.shape[0], 0), np.float32)
    H, W = cam.height, cam.width
    go = np.ones((H, W, 5), np.float32)
    runs: dict = {"float64": [], "float32": []}
    for i in range(repeats + 1):
        for prec in runs:
            dt = np.float64 if prec == "float64" else np.float32
            t0 = time.perf_counter()
            sc = nb._Scene(m, rad, op, rgb, feat, cam, n32.LANES, dtype=dt)
            t1 = time.perf_counter()
            out, tf = np.empty((H, W, 5), np.float32), np.empty((H, W), dt)
            ne, cnt = np.empty((H, W), np.int64), np.empty((H, W), np.int64)
            gE, tl = np.empty((len(sc.lists), 10), dt), np.empty(sc.TW * sc.TH, np.int64)
            if prec == "float64":
                nb._forward(sc.P, sc.F, *sc.geometry, out, tf, ne, cnt)
                t2 = time.perf_counter()
                nb._backward(sc.P, sc.F, *sc.geometry, go, tf, ne, gE, tl)
            else:
                n32._forward32(sc.P, sc.F, sc.offsets, sc.lists, sc.tiles, H, W, sc.TW, out, tf, ne, cnt)
                t2 = time.perf_counter()
                n32._backward32(sc.P, sc.F, sc.offsets, sc.lists, sc.tiles, H, W, sc.TW, go, tf, ne, gE, tl)
            t3 = time.perf_counter()
            grad = np.zeros((sc.N, 8), np.float32)
            nb._project_backward(gE, sc.goff, sc.entry_of, sc.TB, sc.TW, tl, sc.order, sc.Q, sc.R, sc.cam, grad)
            t4 = time.perf_counter()
            if i > 0:
                runs[prec].append((t1 - t0, t2 - t1, t3 - t2, t4 - t3))
    names = ("set-up", "forward", "backward", "reduction + projection backward")
    res = {prec: dict(zip(names, (float(x) for x in np.median(np.array(r), 0)))) for prec, r in runs.items()}
    res["entries"] = int(len(sc.lists))
    return res


_FIRST_CALL = """
import time, numpy as np, torch
t0 = time.perf_counter()
from pipeline.camera import Intrinsics
from pipeline.splat import Camera, render
intr = Intrinsics.from_hfov(32, 24, 90.0)
m = torch.tensor([[0.0, 0.0, 2.0]], requires_grad=True)
out = render(m, torch.ones(1, 3), torch.tensor([0.05]), torch.tensor([0.5]), Camera.from_c2w(np.eye(4), intr),
             backend="numba", return_weights=True)
out.alpha.sum().backward()
# the memory stage's kernels too (sparse splat forward/backward, label pairs, row compaction)
from pipeline.memory import sparse
w = out.weights
rows = sparse.compact_rows(w.pixel, w.gaussian, w.weight, 0.0, 32 * 24)
f = torch.ones(1, 2, requires_grad=True)
sparse.splat_rows(f, *rows[:3], rows[3]).sum().backward()
sparse.label_pairs(rows[3], rows[1], rows[2], torch.zeros(1, dtype=torch.int64), 0.1)
print(time.perf_counter() - t0)
"""


def _first_call_seconds() -> tuple[float, float]:
    """Wall seconds of import + first numba render (forward, backward, weights) in a fresh process:
    with an empty kernel cache (compiles every kernel), then again with that cache filled."""
    root = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=str(root))
        run = lambda: float(subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, cwd=root,  # noqa: E731
                                           capture_output=True, text=True, check=True).stdout.split()[-1])
        return run(), run()


def main(quick: bool = False, results_dir: Path | None = None) -> str:
    W, H = (80, 60) if quick else (160, 120)
    n_main = 5000 if quick else 20000
    n_big = 20000 if quick else 100000
    reps = 2 if quick else 15
    sweep_reps = 2 if quick else 5
    intr = Intrinsics.from_hfov(W, H, 90.0)
    cam = Camera.from_c2w(np.eye(4), intr)
    res: dict = {"resolution": [W, H], "threads": torch.get_num_threads(), "torch": torch.__version__,
                 "machine": platform.processor() or platform.machine(), "quick": quick,
                 "load_average_1min_at_start": round(os.getloadavg()[0], 2)}

    params = _scene(intr, n_main)
    t = _time_interleaved(params, cam, ("numba", "numba32", "torch"), reps)
    (f, b, out), (fn, bn, outn), (f32, b32, out32) = t["torch"], t["numba"], t["numba32"]
    cpu_torch, cpu_numba = _CPU["torch"], _CPU["numba"]
    best_torch, best_numba, best_32 = _BEST["torch"], _BEST["numba"], _BEST["numba32"]
    pairs = _pairs(params, cam)
    visible = int(out.visible.sum())
    # The dense reference costs exactly N x pixels, so it is timed on a band of rows (same Gaussians,
    # principal point shifted) and scaled by H / rows; its values are checked on that band.
    rows = H if quick else H // 15   # 8 of 120 rows (cost and agreement are per row)
    v0 = (H - rows) // 2
    Kb = cam.K.clone()
    Kb[1, 2] -= v0
    band = Camera(cam.viewmat, Kb, W, rows, cam.near)
    c0 = time.process_time()
    fd, bd, ref = _time_fwd_bwd(params, band, "dense", 1)
    cpu_dense = (time.process_time() - c0) * H / rows
    fd, bd = fd * H / rows, bd * H / rows

    def diff(o):
        return max(float((getattr(ref, k) - getattr(o, k)[v0:v0 + rows]).detach().abs().max()) for k in ("color", "depth", "alpha"))

    res["main"] = {"n": n_main, "visible": visible, "pairs": pairs, "torch_fwd_s": f, "torch_bwd_s": b,
                   "numba_fwd_s": fn, "numba_bwd_s": bn,
                   "dense_fwd_s": fd, "dense_bwd_s": bd, "dense_rows_timed": rows, "speedup": (fd + bd) / (f + b),
                   "speedup_numba_vs_torch": (f + b) / (fn + bn),
                   "cpu_s_torch": cpu_torch, "cpu_s_numba": cpu_numba, "cpu_s_dense": cpu_dense,
                   "speedup_cpu_time": cpu_dense / cpu_torch, "speedup_numba_vs_torch_cpu_time": cpu_torch / cpu_numba,
                   "pairs_per_s": pairs / (f + b), "numba_pairs_per_s": pairs / (fn + bn),
                   "repeats": reps, "torch_best_s": best_torch, "numba_best_s": best_numba,
                   "speedup_numba_vs_torch_best": best_torch / best_numba, "numba_pairs_per_s_best": pairs / best_numba,
                   "max_abs_color_diff": diff(out), "numba_max_abs_diff_vs_dense": diff(outn),
                   "numba32_fwd_s": f32, "numba32_bwd_s": b32, "numba32_best_s": best_32,
                   "numba32_pairs_per_s": pairs / (f32 + b32), "numba32_pairs_per_s_best": pairs / best_32,
                   "speedup_numba32_vs_numba": (fn + bn) / (f32 + b32), "numba32_max_abs_diff_vs_dense": diff(out32)}

    big = _scene(intr, n_big, seed=1)
    t = _time_interleaved(big, cam, ("numba", "numba32", "torch"), reps)
    (f2, b2, out2), (fn2, bn2, _), (f32b, b32b, _) = t["torch"], t["numba"], t["numba32"]
    pairs2 = _pairs(big, cam)
    res["big"] = {"n": n_big, "visible": int(out2.visible.sum()), "pairs": pairs2,
                  "torch_fwd_s": f2, "torch_bwd_s": b2, "numba_fwd_s": fn2, "numba_bwd_s": bn2,
                  "speedup_numba_vs_torch": (f2 + b2) / (fn2 + bn2), "numba_pairs_per_s": pairs2 / (fn2 + bn2),
                  "torch_best_s": _BEST["torch"], "numba_best_s": _BEST["numba"],
                  "speedup_numba_vs_torch_best": _BEST["torch"] / _BEST["numba"], "numba_pairs_per_s_best": pairs2 / _BEST["numba"],
                  "numba32_fwd_s": f32b, "numba32_bwd_s": b32b, "numba32_best_s": _BEST["numba32"],
                  "numba32_pairs_per_s": pairs2 / (f32b + b32b), "numba32_pairs_per_s_best": pairs2 / _BEST["numba32"],
                  "speedup_numba32_vs_numba": (fn2 + bn2) / (f32b + b32b)}
    res["kernels_big"] = _kernel_seconds(big, cam, reps)

    res["tile_sweep"] = {}
    for ts in (2, 4, 8, 16):
        ft, bt, _ = _time_fwd_bwd(params, cam, "torch", sweep_reps, tile_size=ts)
        res["tile_sweep"][str(ts)] = ft + bt
    res["numba_tile_sweep"] = {}
    for ts in (4, 8, 16):
        row = {}
        for name, sc in (("20k", params), ("100k", big)):
            ft, bt, _ = _time_fwd_bwd(sc, cam, "numba", sweep_reps, tile_size=ts)
            row[name] = ft + bt
        res["numba_tile_sweep"][str(ts)] = row

    # wide one-hot features (2D-3D association) under no_grad: channels vs sparse weights
    C = 200
    labels = torch.randint(0, C, (n_main,), generator=torch.Generator().manual_seed(0))
    res["onehot"] = {"channels": C}
    with torch.no_grad():
        onehot = torch.nn.functional.one_hot(labels, C).float()
        for be in ("torch", "numba"):
            t0 = time.perf_counter()
            o1 = render(*params, cam, features=onehot, backend=be)
            t1 = time.perf_counter()
            o2 = render(*params, cam, backend=be, return_weights=True)
            lab = splat_labels(o2.weights, labels, C)
            t2 = time.perf_counter()
            res["onehot"][be] = {"features_s": t1 - t0, "weights_plus_splat_labels_s": t2 - t1,
                                 "max_abs_diff": float((o1.features - lab).abs().max())}
    cold, warm = _first_call_seconds()
    res["numba_first_call"] = {"cold_cache_s": cold, "warm_cache_s": warm}

    out_dir = bench_results(results_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "raster.json").write_text(json.dumps(res, indent=2))
    m, bg, oh, fc = res["main"], res["big"], res["onehot"], res["numba_first_call"]
    sweep = ", ".join(f"{k}px {1e3 * v:.0f} ms" for k, v in res["tile_sweep"].items())
    nsweep = ", ".join(f"{k}px {1e3 * v['20k']:.0f} / {1e3 * v['100k']:.0f} ms" for k, v in res["numba_tile_sweep"].items())

    def row(label, be, fw, bw, prs, best):
        return (f"| {label} | {be} | {1e3 * fw:.0f} ms | {1e3 * bw:.0f} ms | {1e3 * (fw + bw):.0f} ms | "
                f"{prs / (fw + bw) / 1e6:.1f} M | {1e3 * best:.0f} ms | {prs / best / 1e6:.1f} M |")

    return "\n".join([
        "## Rasteriser (CPU)",
        "",
        f"{W}x{H}, float32, {res['threads']} torch threads{' (quick mode)' if quick else ''}; 1-minute load average "
        f"{res['load_average_1min_at_start']} at the start (timings under other load are slower and less "
        "stable; the ratios are measured in the same run).",
        "",
        "| scene | backend | forward | backward | fwd+bwd | pairs/s | fastest fwd+bwd | pairs/s (fastest) |",
        "|---|---|---|---|---|---|---|---|",
        row(f"{m['visible']} visible", "numba (compiled)", m["numba_fwd_s"], m["numba_bwd_s"], m["pairs"], m["numba_best_s"]),
        row(f"{m['visible']} visible", "numba32 (float32 lanes)", m["numba32_fwd_s"], m["numba32_bwd_s"], m["pairs"], m["numba32_best_s"]),
        row(f"{m['visible']} visible", "torch (tiled)", m["torch_fwd_s"], m["torch_bwd_s"], m["pairs"], m["torch_best_s"]),
        f"| {m['visible']} visible | dense reference | {m['dense_fwd_s']:.1f} s | {m['dense_bwd_s']:.1f} s | "
        f"{m['dense_fwd_s'] + m['dense_bwd_s']:.1f} s | {m['pairs'] / (m['dense_fwd_s'] + m['dense_bwd_s']) / 1e6:.2f} M | | |",
        row(f"{bg['visible']} visible", "numba (compiled)", bg["numba_fwd_s"], bg["numba_bwd_s"], bg["pairs"], bg["numba_best_s"]),
        row(f"{bg['visible']} visible", "numba32 (float32 lanes)", bg["numba32_fwd_s"], bg["numba32_bwd_s"], bg["pairs"], bg["numba32_best_s"]),
        row(f"{bg['visible']} visible", "torch (tiled)", bg["torch_fwd_s"], bg["torch_bwd_s"], bg["pairs"], bg["torch_best_s"]),
        "",
        f"float32 lanes vs the float64 kernels (same run): **{m['speedup_numba32_vs_numba']:.2f}x** at {m['visible']} visible, "
        f"**{bg['speedup_numba32_vs_numba']:.2f}x** at {bg['visible']} ({bg['numba32_pairs_per_s'] / 1e6:.1f} M pairs/s; target >= 50 M); "
        f"max |difference to the dense reference| {m['numba32_max_abs_diff_vs_dense']:.1e}.",
        "",
        f"Where the time goes at {bg['visible']} visible ({bg['pairs']} pairs, {res['kernels_big']['entries']} tile-list entries; "
        "median ms per kernel, threads as above):",
        "",
        "| kernel | " + " | ".join(k for k in res["kernels_big"]["float64"]) + " |",
        "|---|" + "---:|" * len(res["kernels_big"]["float64"]),
        *(f"| {prec} | " + " | ".join(f"{1e3 * v:.1f}" for v in res["kernels_big"][prec].values()) + " |"
          for prec in ("float64", "float32")),
        "",
        f"Medians of {reps} runs with numba and torch interleaved (one of each per repetition); \"fastest\" is the "
        "quickest of those runs (a shared machine only ever adds time, so it is the better estimate of the code's own cost).",
        f"Speed-up numba vs tiled torch (forward+backward, same run): **{m['speedup_numba_vs_torch']:.1f}x** wall at "
        f"{m['visible']} visible ({m['speedup_numba_vs_torch_cpu_time']:.1f}x CPU time; fastest runs "
        f"{m['speedup_numba_vs_torch_best']:.1f}x), **{bg['speedup_numba_vs_torch']:.1f}x** at {bg['visible']} "
        f"(fastest runs {bg['speedup_numba_vs_torch_best']:.1f}x); target >= 10x, >= 20 M pairs/s.",
        f"Speed-up torch vs dense: {m['speedup']:.0f}x wall, {m['speedup_cpu_time']:.0f}x CPU time "
        f"(dense timed on {m['dense_rows_timed']} of {H} rows and scaled, its cost being linear in pixels); "
        f"{m['pairs']} contributing Gaussian-pixel pairs; max |difference to the float32 dense reference| (colour, depth, silhouette; the gaps are borderline pairs at the 1/255 cut-off, evaluated in float32 by the reference and in float64 by numba or by another float32 formula by torch, each worth up to T/255 of a channel; the 1e-5 agreement is checked in tests/splat): "
        f"numba {m['numba_max_abs_diff_vs_dense']:.1e}, torch {m['max_abs_color_diff']:.1e}.",
        f"Tile-size sweep (fwd+bwd): torch {sweep}; numba (20k / 100k) {nsweep}.",
        f"One-hot features, C = {oh['channels']} (no grad): as feature channels torch "
        f"{1e3 * oh['torch']['features_s']:.0f} ms, numba {1e3 * oh['numba']['features_s']:.0f} ms; as return_weights + "
        f"splat_labels torch {1e3 * oh['torch']['weights_plus_splat_labels_s']:.0f} ms, numba "
        f"{1e3 * oh['numba']['weights_plus_splat_labels_s']:.0f} ms.",
        f"numba first call (fresh process, import + forward + backward + weights + the memory stage's sparse kernels): "
        f"{fc['cold_cache_s']:.1f} s with an "
        f"empty kernel cache (compilation), {fc['warm_cache_s']:.1f} s with the cache filled.",
        "",
    ])


if __name__ == "__main__":
    print(main(quick="--quick" in sys.argv))
