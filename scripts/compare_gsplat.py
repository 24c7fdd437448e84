"""Compare the gsplat CUDA backend with the torch (tiled) backend on a GPU.

Renders random SplaTAM-like scenes with both backends on CUDA (float32) and prints the maximum and
mean absolute differences of colour, depth, silhouette and features, the relative difference of the
gradients with respect to means, rgb, radius and opacity, and the forward+backward times.
Opacities stay below 0.99 by default so the one known difference (gsplat clamps alpha at 0.999,
the torch backends at 0.99) does not show; ``--opaque`` includes opacities up to 1 to expose it.

Usage: ``.venv/bin/python scripts/compare_gsplat.py [--n 20000] [--width 160 --height 120] [--opaque]``.
Exits 0 when the agreement is within tolerance, 1 otherwise, 2 when no GPU/gsplat is available.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.camera import Intrinsics, look_at  # noqa: E402
from pipeline.splat import Camera, render  # noqa: E402
from pipeline.splat import gsplat_backend  # noqa: E402


def scene(intr: Intrinsics, n: int, seed: int, opaque: bool, C: int):
    g = np.random.default_rng(seed)
    u, v = g.uniform(-0.5, intr.width - 0.5, n), g.uniform(-0.5, intr.height - 0.5, n)
    d = g.uniform(1.0, 4.0, n)
    pts = np.stack([(u - intr.cx) / intr.fx * d, (v - intr.cy) / intr.fy * d, d], 1)
    rad = d / intr.fx * g.uniform(0.7, 3.0, n)
    op = g.uniform(0.05, 1.0 if opaque else 0.95, n)
    return [torch.tensor(x, dtype=torch.float32, device="cuda")
            for x in (pts, g.uniform(0, 1, (n, 3)), rad, op, g.normal(size=(n, C)))]


def run(params, cam, backend):
    ps = [p.clone().requires_grad_(True) for p in params]
    torch.cuda.synchronize()
    t0 = time.perf_counter()
    out = render(ps[0], ps[1], ps[2], ps[3], cam, features=ps[4], backend=backend)
    g = torch.Generator(device="cuda").manual_seed(1)
    loss = sum((t * torch.rand(t.shape, generator=g, device="cuda")).sum()
               for t in (out.color, out.depth, out.alpha, out.features))
    loss.backward()
    torch.cuda.synchronize()
    return out, [p.grad for p in ps], time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--height", type=int, default=120)
    ap.add_argument("--channels", type=int, default=8)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--opaque", action="store_true")
    ap.add_argument("--tol", type=float, default=1e-3, help="max abs image difference allowed")
    ap.add_argument("--json", type=str, default=None, help="also write the report here")
    args = ap.parse_args()
    if not gsplat_backend.available():
        print("compare_gsplat: needs CUDA and the gsplat package (pip install gsplat); nothing compared")
        return 2
    intr = Intrinsics.from_hfov(args.width, args.height, 90.0)
    report, ok = [], True
    for seed in range(args.seeds):
        c2w = np.eye(4) if seed == 0 else look_at(np.array([0.1 * seed, 0.05, -0.2]), np.array([0.0, 0.0, 2.5]))
        cam = Camera.from_c2w(c2w, intr, device="cuda")
        params = scene(intr, args.n, seed, args.opaque, args.channels)
        run(params, cam, "gsplat")                                            # warm-up (CUDA kernels, JIT)
        run(params, cam, "torch")
        a, ga, ta = run(params, cam, "torch")
        b, gb, tb = run(params, cam, "gsplat")
        row = {"seed": seed, "visible": int(a.visible.sum()), "torch_s": ta, "gsplat_s": tb}
        for name in ("color", "depth", "alpha", "features"):
            d = (getattr(a, name) - getattr(b, name)).abs()
            row[f"{name}_max"], row[f"{name}_mean"] = float(d.max()), float(d.mean())
            ok &= row[f"{name}_max"] <= args.tol * (10 if name in ("depth", "features") else 1)
        for name, x, y in zip(("means", "rgb", "radius", "opacity", "features"), ga, gb):
            rel = float((x - y).norm() / y.norm().clamp_min(1e-12))
            row[f"grad_{name}_rel"] = rel
            ok &= rel <= 1e-2
        report.append(row)
        print(json.dumps(row))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
    print("compare_gsplat:", "AGREE" if ok else "DISAGREE")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
