"""Reconstruction benchmark (mapping): the demo house with the default CPU config.

Measured, each from a fresh library call on the cached ``explore`` artifact (computed first if
missing):

* the default run (``recon=default``): wall time of frame preparation + mapping + the final
  evaluation over every frame, peak RSS of the process while it runs, mean PSNR / depth L1
  over all frames, Gaussian count. Targets: under 10 minutes on 2 cores, under 6 GB.
* keyframe retrieval on vs off (``recon.keyframes=false``, p2 iterations spent on the current
  frame): mean PSNR over all frames of the recording (the paper: 27.20 vs 21.15 dB).
* cost growth: time and Gaussian count against the number of frames (the first quarter, half
  and all of the recording) and against the render resolution: ``recon.resolution_scale`` 0.5 and 1.0
  of the recorded frames (demo: 80x60, 160x120) and the same trajectory rendered again by the
  world's sensor at twice the resolution (320x240; mapping never upsamples frames, and a new
  exploration at 320x240 would follow another, shorter path).

Quick mode: the first 16 frames of the ``tiny`` house with ``recon=fast`` (checks that the
script runs; numbers are not meaningful).

Studies (not part of ``make bench``): ``python -m benchmarks.bench_recon study 0 1`` (32-frame
prefixes of dev houses, ``STUDY_CONFIGS``) and ``python -m benchmarks.bench_recon study-full`` (the
whole demo recording, ``FULL_CONFIGS``: quality per second of the mapping knobs).
"""

from __future__ import annotations

import json
import os
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import psutil

from pipeline.studies import bench_results

ROOT = Path(__file__).resolve().parents[1]

PAPER_PSNR = {"on": 27.20, "off": 21.15}
TARGET_SECONDS = 600.0
TARGET_BYTES = 6 * 2**30


class PeakRSS:
    """Peak resident memory of this process, sampled every ``interval`` seconds."""

    def __init__(self, interval: float = 0.1):
        self.interval, self.peak = interval, 0
        self._proc = psutil.Process()
        self._stop = threading.Event()

    def _loop(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, self._proc.memory_info().rss)
            self._stop.wait(self.interval)

    def __enter__(self):
        self.peak = self._proc.memory_info().rss
        self._t = threading.Thread(target=self._loop, daemon=True)
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()
        self.peak = max(self.peak, self._proc.memory_info().rss)


def _load(scene: str, recon_overrides: list[str]):
    from pipeline.runner import compose, run_target
    from pipeline.splat.config import ReconConfig

    cfg = compose([f"scene={scene}", "runtime.progress=false", *recon_overrides])
    explore = run_target(cfg, "explore", report=lambda s: None)["explore"]
    from omegaconf import OmegaConf

    return explore, ReconConfig(**OmegaConf.to_container(cfg.recon, resolve=True))


def _replay(scene: str, explore, factor: int = 2) -> dict:
    """The recording's own trajectory rendered again at ``factor`` x its resolution (same house, poses
    and sensor settings): {rgb [F, H, W, 3] u8, depth [F, H, W] f16 m, c2w [F, 4, 4], ids [F], intr}."""
    from pipeline.camera import Intrinsics
    from pipeline.runner import compose
    from pipeline.world.house import generate_house
    from pipeline.world.render import Renderer
    from stages.reconstruct import read_poses

    sc = compose([f"scene={scene}"]).scene
    intr = Intrinsics.from_dict(explore.attrs["intrinsics"]).scaled(factor)
    ids, c2w = read_poses(explore)
    renderer = Renderer.from_house(generate_house(sc))
    rng = np.random.default_rng(0)
    frames = [renderer.render(p, intr, (sc.camera.depth_min, sc.camera.depth_max), sc.camera.depth_noise_std, rng)
              for p in c2w]
    return dict(rgb=np.stack([f.rgb for f in frames]), depth=np.stack([f.depth.astype(np.float16) for f in frames]),
                c2w=c2w, ids=ids, intr=intr)


def _run(explore, cfg, n_frames: int | None = None, replay: dict | None = None) -> dict:
    """Map the explore recording (or a ``replay`` of it, see :func:`_replay`) and measure it."""
    import torch

    from pipeline.camera import Intrinsics
    from pipeline.splat.mapping import prepare_frames, reconstruct
    from stages.reconstruct import read_poses

    torch.manual_seed(0)
    if replay is None:
        z = explore.zarr("frames")
        intr = Intrinsics.from_dict(explore.attrs["intrinsics"])
        ids, c2w = read_poses(explore)
        rgb, depth = z["rgb"], z["depth"]
    else:
        rgb, depth, c2w, ids, intr = (replay[k] for k in ("rgb", "depth", "c2w", "ids", "intr"))
    n = len(ids) if n_frames is None else min(n_frames, len(ids))
    with PeakRSS() as mem:
        t0, c0 = time.perf_counter(), time.process_time()
        frames = prepare_frames(rgb[:n], depth[:n], c2w[:n], intr, cfg, frame_ids=ids[:n])
        res = reconstruct(frames, cfg, progress=False)
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    m = res.metrics
    ev = m[m.kind == "eval"]
    return dict(
        frames=n, mapped=res.summary["n_mapped"], width=frames.intr.width, height=frames.intr.height,
        seconds=round(seconds, 1), cpu_seconds=round(cpu, 1), mapping_seconds=round(res.summary["mapping_seconds"], 1),
        peak_rss_gb=round(mem.peak / 2**30, 2), n_gaussians=res.summary["n_gaussians"],
        mean_psnr=round(float(ev.psnr.mean()), 2), mean_depth_l1=round(float(np.nanmean(ev.depth_l1)), 4),
        mapped_frames_psnr=round(float(ev[ev.frame.isin(m[m.kind == "mapping"].frame)].psnr.mean()), 2),
    )


def main(quick: bool = False, results_dir: Path | None = None) -> str:
    import torch

    threads = int(os.environ.get("BENCH_THREADS", "2"))
    torch.set_num_threads(threads)
    scene, prof = ("tiny", ["recon=fast"]) if quick else ("demo", [])
    explore, cfg = _load(scene, prof)
    n_all = 16 if quick else None

    default = _run(explore, cfg, n_all)
    off = _run(explore, replace(cfg, keyframes=False), n_all)
    n_total = default["frames"]
    growth_frames = []
    for frac in (0.25, 0.5):
        growth_frames.append(_run(explore, cfg, max(1, int(round(n_total * frac)))))
    growth_frames.append(default)
    growth_res = [_run(explore, replace(cfg, resolution_scale=0.5 * cfg.resolution_scale), n_all), default]
    if not quick:
        growth_res.append(_run(explore, cfg, replay=_replay(scene, explore)))

    out = dict(
        scene=scene, quick=quick, torch_threads=threads,
        config={k: getattr(cfg, k) for k in ("frame_stride", "resolution_scale", "iters_current", "iters_keyframes",
                                             "densify_pixel_stride", "psnr_refresh_every", "backend")},
        default=default, keyframes_off=off, growth_frames=growth_frames, growth_resolution=growth_res,
        targets=dict(seconds=TARGET_SECONDS, peak_rss_gb=TARGET_BYTES / 2**30,
                     time_ok=default["seconds"] < TARGET_SECONDS, memory_ok=default["peak_rss_gb"] * 2**30 < TARGET_BYTES,
                     retrieval_wins=default["mean_psnr"] > off["mean_psnr"]),
        paper_psnr=PAPER_PSNR,
    )
    out_dir = bench_results(results_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "recon.json").write_text(json.dumps(out, indent=1))

    c = out["config"]
    lines = [
        "## recon: SplaTAM-style mapping",
        "",
        f"Scene `{scene}`{' (quick: first 16 frames, recon=fast)' if quick else ''}, {n_total} frames, torch "
        f"{threads} threads, backend `{c['backend']}`; mapped every {c['frame_stride']}th frame at "
        f"{default['width']}x{default['height']}, p1 = {c['iters_current']}, p2 = {c['iters_keyframes']}, densify stride "
        f"{c['densify_pixel_stride']}. PSNR / depth L1 are means over **every** frame of the recording.",
        "",
        "| run | time (s) | peak RSS (GB) | Gaussians | mean PSNR (dB) | mean depth L1 (m) |",
        "|---|---|---|---|---|---|",
        f"| default (keyframes on) | {default['seconds']} | {default['peak_rss_gb']} | {default['n_gaussians']} | "
        f"{default['mean_psnr']} | {default['mean_depth_l1']} |",
        f"| keyframes off | {off['seconds']} | {off['peak_rss_gb']} | {off['n_gaussians']} | {off['mean_psnr']} | "
        f"{off['mean_depth_l1']} |",
        "",
        f"Targets: time < {TARGET_SECONDS:.0f} s: **{'yes' if out['targets']['time_ok'] else 'NO'}**; "
        f"peak < 6 GB: **{'yes' if out['targets']['memory_ok'] else 'NO'}**; retrieval beats no retrieval: "
        f"**{'yes' if out['targets']['retrieval_wins'] else 'NO'}** ({default['mean_psnr']} vs {off['mean_psnr']} dB; "
        f"paper {PAPER_PSNR['on']} vs {PAPER_PSNR['off']}).",
        "",
        "Cost growth:",
        "",
        "| frames | mapped | resolution | time (s) | mapping (s) | Gaussians | mean PSNR (dB) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in growth_frames + growth_res[:1] + growth_res[2:]:
        lines.append(f"| {r['frames']} | {r['mapped']} | {r['width']}x{r['height']} | {r['seconds']} | "
                     f"{r['mapping_seconds']} | {r['n_gaussians']} | {r['mean_psnr']} |")
    return "\n".join(lines) + "\n"


# Tuning study of the CPU defaults (docs/reconstruction.md, "CPU defaults study"): dev houses only
# (pipeline/world/splits.py: demo = seed 0, and seed 1), the first STUDY_FRAMES frames of each recording,
# one torch thread per run; (frame_stride, iters_current, iters_keyframes, densify_pixel_stride).
# (Sized to run on a shared 2-core machine.)
STUDY_FRAMES = 32
STUDY_CONFIGS = [(4, 4, 8, 2), (4, 8, 16, 2), (2, 4, 8, 2), (2, 8, 16, 2), (4, 16, 32, 2), (4, 8, 16, 1),
                 (2, 2, 4, 2), (1, 2, 4, 2), (1, 4, 8, 2)]


def study(seed: int, configs=STUDY_CONFIGS, n_frames: int = STUDY_FRAMES) -> list[dict]:
    """Mean PSNR / depth L1 over the first ``n_frames`` frames of dev house ``seed`` for each config."""
    import torch

    from pipeline.world.splits import check_split

    check_split([seed], "dev")
    torch.set_num_threads(1)
    explore, cfg = _load("demo", [f"scene.seed={seed}"])
    rows = []
    for stride, p1, p2, dstride in configs:
        c = replace(cfg, frame_stride=stride, iters_current=p1, iters_keyframes=p2, densify_pixel_stride=dstride)
        r = _run(explore, c, n_frames)
        r.update(seed=seed, frame_stride=stride, iters_current=p1, iters_keyframes=p2, densify_pixel_stride=dstride)
        print(json.dumps(r), flush=True)
        rows.append(r)
    return rows


# Whole-recording trade-off points ("spend the speed"): the demo house (dev), every frame,
# 2 torch threads, the default against twice the iterations and against twice the mapped frames.
FULL_CONFIGS = [(4, 4, 8, 2), (4, 8, 16, 2), (2, 4, 8, 2)]


def study_full(configs=FULL_CONFIGS) -> list[dict]:
    """Whole demo recording per config: wall seconds, mean PSNR / depth L1 over all frames."""
    import torch

    torch.set_num_threads(int(os.environ.get("BENCH_THREADS", "2")))
    explore, cfg = _load("demo", [])
    rows = []
    for stride, p1, p2, dstride in configs:
        c = replace(cfg, frame_stride=stride, iters_current=p1, iters_keyframes=p2, densify_pixel_stride=dstride)
        r = _run(explore, c)
        r.update(frame_stride=stride, iters_current=p1, iters_keyframes=p2, densify_pixel_stride=dstride)
        print(json.dumps(r), flush=True)
        rows.append(r)
    return rows


if __name__ == "__main__":
    import sys

    out_dir = bench_results()
    out_dir.mkdir(parents=True, exist_ok=True)
    if sys.argv[1:2] == ["study"]:
        out = [r for s in sys.argv[2:] for r in study(int(s))]
        (out_dir / "recon_study.json").write_text(json.dumps(out, indent=1))
    elif sys.argv[1:2] == ["study-full"]:
        (out_dir / "recon_study_full.json").write_text(json.dumps(study_full(), indent=1))
    else:
        print(main(quick="quick" in sys.argv[1:]))
