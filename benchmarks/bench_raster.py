"""Rasteriser benchmark: tiled torch backend vs the dense reference (forward + backward, CPU).

Scenes are SplaTAM-like: Gaussians spread over the view frustum at 1-4 m, radius ~ depth / focal
(0.7-1.5 px standard deviation before the 0.3 px^2 dilation), opacity 0.3-0.95. Reported:
forward+backward time of both backends at 160x120 with 20 000 visible Gaussians (target: torch
>= 10x faster than dense), the throughput in contributing Gaussian-pixel pairs (w > 0) per second,
the 100 000-Gaussian case, the tile-size sweep and the wide-feature (one-hot, C = 200) paths.

Run: ``.venv/bin/python -m benchmarks.bench_raster`` (``--quick`` for a small smoke run).
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

from pipeline.camera import Intrinsics
from pipeline.splat import Camera, render, splat_labels

RESULTS = Path(__file__).resolve().parent / "results" / "raster.json"


def _scene(intr: Intrinsics, n: int, seed: int = 0):
    g = np.random.default_rng(seed)
    u = g.uniform(-0.5, intr.width - 0.5, n)
    v = g.uniform(-0.5, intr.height - 0.5, n)
    d = g.uniform(1.0, 4.0, n)
    pts = np.stack([(u - intr.cx) / intr.fx * d, (v - intr.cy) / intr.fy * d, d], 1)
    rad = d / intr.fx * g.uniform(0.7, 1.5, n)
    cols = (pts, g.uniform(0, 1, (n, 3)), rad, g.uniform(0.3, 0.95, n))
    return [torch.tensor(c, dtype=torch.float32) for c in cols]


def _time_fwd_bwd(params, cam, backend, repeats, **kw):
    """Median wall seconds of forward, backward over ``repeats`` runs (after one warm-up when repeats > 1)."""
    times = []
    for i in range(repeats + (1 if repeats > 1 else 0)):
        ps = [p.clone().requires_grad_(True) for p in params]
        t0 = time.perf_counter()
        out = render(*ps, cam, backend=backend, **kw)
        t1 = time.perf_counter()
        (out.color.sum() + out.depth.sum() + out.alpha.sum()).backward()
        t2 = time.perf_counter()
        if repeats == 1 or i > 0:
            times.append((t1 - t0, t2 - t1))
    f, b = np.median(np.array(times), 0)
    return float(f), float(b), out


def _pairs(params, cam) -> int:
    with torch.no_grad():
        return int(len(render(*params, cam, backend="torch", return_weights=True).weights.weight))


def main(quick: bool = False) -> str:
    W, H = (80, 60) if quick else (160, 120)
    n_main = 5000 if quick else 20000
    n_big = 20000 if quick else 100000
    reps = 2 if quick else 5
    intr = Intrinsics.from_hfov(W, H, 90.0)
    cam = Camera.from_c2w(np.eye(4), intr)
    res: dict = {"resolution": [W, H], "threads": torch.get_num_threads(), "torch": torch.__version__,
                 "machine": platform.processor() or platform.machine(), "quick": quick}

    params = _scene(intr, n_main)
    c0 = time.process_time()
    f, b, out = _time_fwd_bwd(params, cam, "torch", reps)
    cpu_torch = (time.process_time() - c0) / (reps + (1 if reps > 1 else 0))
    pairs = _pairs(params, cam)
    visible = int(out.visible.sum())
    # The dense reference costs exactly N x pixels, so it is timed on a band of rows (same Gaussians,
    # principal point shifted) and scaled by H / rows; its values are checked on that band.
    rows = H if quick else H // 4
    v0 = (H - rows) // 2
    Kb = cam.K.clone()
    Kb[1, 2] -= v0
    band = Camera(cam.viewmat, Kb, W, rows, cam.near)
    c0 = time.process_time()
    fd, bd, ref = _time_fwd_bwd(params, band, "dense", 1)
    cpu_dense = (time.process_time() - c0) * H / rows
    fd, bd = fd * H / rows, bd * H / rows
    err = float((ref.color - out.color[v0:v0 + rows]).detach().abs().max())
    res["main"] = {"n": n_main, "visible": visible, "pairs": pairs, "torch_fwd_s": f, "torch_bwd_s": b,
                   "dense_fwd_s": fd, "dense_bwd_s": bd, "dense_rows_timed": rows, "speedup": (fd + bd) / (f + b),
                   "cpu_s_torch": cpu_torch, "cpu_s_dense": cpu_dense, "speedup_cpu_time": cpu_dense / cpu_torch,
                   "pairs_per_s": pairs / (f + b), "max_abs_color_diff": err}

    big = _scene(intr, n_big, seed=1)
    f2, b2, out2 = _time_fwd_bwd(big, cam, "torch", reps)
    res["big"] = {"n": n_big, "visible": int(out2.visible.sum()), "pairs": _pairs(big, cam),
                  "torch_fwd_s": f2, "torch_bwd_s": b2}

    res["tile_sweep"] = {}
    for ts in (2, 4, 8, 16):
        ft, bt, _ = _time_fwd_bwd(params, cam, "torch", max(1, reps - 2), tile_size=ts)
        res["tile_sweep"][str(ts)] = ft + bt

    # wide one-hot features (2D-3D association) under no_grad: channels vs sparse weights
    C = 200
    labels = torch.randint(0, C, (n_main,), generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        onehot = torch.nn.functional.one_hot(labels, C).float()
        t0 = time.perf_counter()
        o1 = render(*params, cam, features=onehot, backend="torch")
        t1 = time.perf_counter()
        o2 = render(*params, cam, backend="torch", return_weights=True)
        lab = splat_labels(o2.weights, labels, C)
        t2 = time.perf_counter()
    res["onehot"] = {"channels": C, "features_s": t1 - t0, "weights_plus_splat_labels_s": t2 - t1,
                     "max_abs_diff": float((o1.features - lab).abs().max())}

    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(res, indent=2))
    m, bg, oh = res["main"], res["big"], res["onehot"]
    sweep = ", ".join(f"{k}px {1e3 * v:.0f} ms" for k, v in res["tile_sweep"].items())
    return "\n".join([
        "## Rasteriser (CPU)",
        "",
        f"{W}x{H}, float32, {res['threads']} torch threads{' (quick mode)' if quick else ''}.",
        "",
        "| scene | backend | forward | backward | fwd+bwd | pairs/s |",
        "|---|---|---|---|---|---|",
        f"| {m['visible']} visible | torch (tiled) | {1e3 * m['torch_fwd_s']:.0f} ms | {1e3 * m['torch_bwd_s']:.0f} ms | "
        f"{1e3 * (m['torch_fwd_s'] + m['torch_bwd_s']):.0f} ms | {m['pairs_per_s'] / 1e6:.1f} M |",
        f"| {m['visible']} visible | dense reference | {m['dense_fwd_s']:.1f} s | {m['dense_bwd_s']:.1f} s | "
        f"{m['dense_fwd_s'] + m['dense_bwd_s']:.1f} s | {m['pairs'] / (m['dense_fwd_s'] + m['dense_bwd_s']) / 1e6:.2f} M |",
        f"| {bg['visible']} visible | torch (tiled) | {1e3 * bg['torch_fwd_s']:.0f} ms | {1e3 * bg['torch_bwd_s']:.0f} ms | "
        f"{1e3 * (bg['torch_fwd_s'] + bg['torch_bwd_s']):.0f} ms | {bg['pairs'] / (bg['torch_fwd_s'] + bg['torch_bwd_s']) / 1e6:.1f} M |",
        "",
        f"Speed-up torch vs dense (forward+backward): **{m['speedup']:.0f}x** wall, {m['speedup_cpu_time']:.0f}x CPU time "
        f"(target >= 10x; dense timed on {m['dense_rows_timed']} of {H} rows and scaled, its cost being linear in pixels); "
        f"{m['pairs']} contributing Gaussian-pixel pairs; max |colour difference| {m['max_abs_color_diff']:.1e}.",
        f"Tile-size sweep (fwd+bwd, {m['visible']} visible): {sweep}.",
        f"One-hot features, C = {oh['channels']} (no grad): as feature channels {1e3 * oh['features_s']:.0f} ms, "
        f"as return_weights + splat_labels {1e3 * oh['weights_plus_splat_labels_s']:.0f} ms.",
        "",
    ])


if __name__ == "__main__":
    print(main(quick="--quick" in sys.argv))
