"""Table VI(a): build time, query latency and storage of LagMemo vs VLMaps on one scene.

``main(quick)`` runs the pipeline through ``score`` (reusing cached artifacts), then

* build time: LagMemo = wall time of its own stages (reconstruct + memory) from their manifests;
  VLMaps = the ``vlmaps`` stage's fusion time, re-measured now (explore and perceive are shared
  by both methods and left out of both);
* query latency: every goal embedding queried against both indexes now, same process, median of
  ``repeats`` per goal, then the mean over goals (goal encoding is shared and reported apart);
* storage: bytes of what each method keeps to answer queries: LagMemo = gaussians.zarr +
  features.zarr + codebook.parquet; VLMaps = grid.zarr.

Quick mode: ``scene=tiny`` with every group's ``fast`` profile.
"""

from __future__ import annotations

import json
import platform
import socket
import statistics
import time
from pathlib import Path

import numpy as np

from pipeline.studies import bench_results

ROOT = Path(__file__).resolve().parents[1]


def fast_overrides(scene: str = "tiny") -> list[str]:
    """``scene=<scene>`` plus ``<group>=fast`` for every config group that has a fast profile."""
    conf = ROOT / "conf"
    groups = sorted(p.parent.name for p in conf.glob("*/fast.yaml") if p.parent.name not in ("scene", "hydra"))
    return [f"scene={scene}"] + [f"{g}=fast" for g in groups]


def _bytes(art, prefixes: tuple[str, ...]) -> int:
    return int(sum(v for k, v in art.file_sizes.items() if k.split("/")[0] in prefixes))


def _median_ms(fn, repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(ts)


def measure(overrides: list[str], repeats: int = 3) -> dict:
    from pipeline import runner
    from pipeline.baselines.vlmaps import VLMapIndex, build_grid, grid_extent
    from pipeline.baselines.vlmaps.io import fixed_list_to_numpy, iter_frames
    from pipeline.camera import Intrinsics
    from pipeline.memory.query import MemoryIndex

    cfg = runner.compose(overrides + ["runtime.progress=false"])
    runner.configure_threads(cfg)
    arts = runner.run_target(cfg, "score", report=lambda s: None)
    rec, mem, vl, loc, explore = (arts[n] for n in ("reconstruct", "memory", "vlmaps", "localize", "explore"))

    # VLMaps build, re-measured
    b = cfg.baseline
    m = explore.zarr("map")
    origin, shape = grid_extent(m.attrs["origin_xz"], m["navigable"].shape, float(m.attrs["cell_m"]), float(b.cell_m), float(b.pad_m))
    t0 = time.perf_counter()
    frames, n, dim = iter_frames(explore, arts["perceive"], int(b.frame_stride))
    build_grid(frames, Intrinsics.from_dict(explore.attrs["intrinsics"]), b, origin, shape,
               float(explore.attrs.get("floor_y", 0.0)), dim, n_frames=n)
    vl_build = time.perf_counter() - t0
    lag_build = float(rec.manifest["wall_seconds"]) + float(mem.manifest["wall_seconds"])

    emb_t = loc.arrow("goal_embeddings")
    emb = fixed_list_to_numpy(emb_t.column("embedding"))
    lag_idx = MemoryIndex.from_artifact(mem, cfg.localize.lagmemo)
    vq = cfg.localize.vlmaps
    vocab = None
    if vq.mode != "threshold":   # the label-set / contrast rules need the vocabulary's embeddings (as in localize)
        from pipeline.perception import build_encoder

        vocab = build_encoder(cfg.perception).encode_text(list(vq.vocabulary))
    vl_idx = VLMapIndex.from_artifact(vl, vq, vocab)
    lat = {}
    for name, idx in (("lagmemo", lag_idx), ("vlmaps", vl_idx)):
        lat[name] = float(np.mean([_median_ms(lambda e=e: idx.query(e, 5), repeats) for e in emb])) if len(emb) else float("nan")

    storage = {"lagmemo": _bytes(rec, ("gaussians.zarr",)) + _bytes(mem, ("features.zarr", "codebook.parquet")),
               "vlmaps": _bytes(vl, ("grid.zarr",))}
    hosts = sorted({a.manifest.get("host", "?") for a in (rec, mem)})
    return {
        "scene": str(cfg.scene.name), "overrides": overrides, "host": socket.gethostname(),
        "platform": platform.platform(), "lagmemo_build_hosts": hosts, "n_goals": int(len(emb)),
        "build_s": {"lagmemo": lag_build, "vlmaps": vl_build},
        "build_s_breakdown": {"reconstruct": float(rec.manifest["wall_seconds"]), "memory": float(mem.manifest["wall_seconds"]),
                              "vlmaps_stage": float(vl.manifest["wall_seconds"])},
        "query_ms": lat, "encode_ms_mean": loc.attrs.get("mean_encode_ms"),
        "storage_bytes": storage,
        "ratio_lagmemo_over_vlmaps": {
            "build": lag_build / vl_build if vl_build > 0 else None,
            "query": lat["lagmemo"] / lat["vlmaps"] if lat["vlmaps"] > 0 else None,
            "storage": storage["lagmemo"] / storage["vlmaps"] if storage["vlmaps"] > 0 else None,
        },
        "keys": {n: a.key for n, a in arts.items()},
    }


def markdown(r: dict) -> str:
    rat = r["ratio_lagmemo_over_vlmaps"]
    f = lambda x, p=2: "-" if x is None else f"{x:.{p}f}"  # noqa: E731
    g = lambda x: "-" if x is None else f"{x:.3g}"  # noqa: E731
    return "\n".join([
        f"### Table VI(a): efficiency on scene `{r['scene']}`",
        "",
        f"Host `{r['host']}` ({r['platform']}); overrides `{' '.join(r['overrides']) or '(none)'}`; "
        f"{r['n_goals']} goals. LagMemo build time from its stage manifests (host {', '.join(r['lagmemo_build_hosts'])}); "
        "VLMaps build and both query latencies measured in this run. Shared stages (explore, perceive, goal encoding) excluded.",
        "",
        "| | LagMemo | VLMaps | LagMemo / VLMaps |",
        "|---|---:|---:|---:|",
        f"| Build time (s) | {f(r['build_s']['lagmemo'], 1)} | {f(r['build_s']['vlmaps'], 1)} | {g(rat['build'])} |",
        f"| Query latency (ms/goal) | {f(r['query_ms']['lagmemo'], 3)} | {f(r['query_ms']['vlmaps'], 3)} | {g(rat['query'])} |",
        f"| Storage (MB) | {f(r['storage_bytes']['lagmemo'] / 1e6, 2)} | {f(r['storage_bytes']['vlmaps'] / 1e6, 2)} | {g(rat['storage'])} |",
        "",
        f"Goal encoding (shared): {f(r['encode_ms_mean'], 2)} ms/goal. LagMemo build = reconstruct "
        f"{f(r['build_s_breakdown']['reconstruct'], 1)} s + memory {f(r['build_s_breakdown']['memory'], 1)} s.",
        "",
    ])


def main(quick: bool = False, results_dir: Path | None = None) -> str:
    overrides = fast_overrides("tiny") if quick else []
    r = measure(overrides)
    out_dir = bench_results(results_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "eval.json").write_text(json.dumps(r, indent=2))
    return markdown(r)


if __name__ == "__main__":
    import sys

    print(main(quick="--quick" in sys.argv))
