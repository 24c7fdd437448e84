"""Language memory: build time per phase, query latency (look-up + entry locations) and storage.

``main(quick)`` runs the ``memory`` stage (and its upstream, reusing cached artifacts) for both
quantizers, then measures in this process:

* query latency: ``MemoryIndex.query`` (cosine against every entry / decoded Gaussian, top-5 with
  the distinct-location rule, centroids) for ``n_queries`` goal-like embeddings, median in ms; the
  embeddings are real vision-language features of the scene's masks (what a goal encoder returns
  lives in the same space; the encoder's own time is reported by the localize stage);
* storage: bytes on disk of the memory artifact (features.zarr with the Gaussian means, opacity,
  per-Gaussian features and entry ids; codebook.parquet; memory.ply; decoder.zarr) and of the
  reconstruct artifact's gaussians.zarr, in MB;
* build: the stage's wall time and its phases (weights cache, features, codebook, association).

Targets: median latency < 5 ms on the demo house, whole memory < 20 MB.
Quick mode: ``scene=tiny memory=fast recon=fast``.
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import numpy as np

from pipeline.studies import bench_results

ROOT = Path(__file__).resolve().parents[1]
LATENCY_TARGET_MS = 5.0
STORAGE_TARGET_MB = 20.0


def _mb(art, names: tuple[str, ...]) -> float:
    return sum(v for k, v in art.file_sizes.items() if k.split("/")[0] in names) / 2**20


def measure(overrides: list[str], n_queries: int = 200, seed: int = 0) -> dict:
    from pipeline import runner
    from pipeline.memory.query import MemoryIndex

    out: dict = {"overrides": overrides}
    for quantizer in ("codebook", "autoencoder"):
        cfg = runner.compose(overrides + [f"memory.quantizer={quantizer}", "runtime.progress=false"])
        runner.configure_threads(cfg)
        t0 = time.perf_counter()
        arts = runner.run_target(cfg, "memory")
        mem, rec, per = arts["memory"], arts["reconstruct"], arts["perceive"]
        feats = np.stack(per.table("masks")["feature"].to_numpy()).astype(np.float32)
        rng = np.random.default_rng(seed)
        queries = feats[rng.choice(len(feats), size=min(n_queries, len(feats)), replace=False)]
        index = MemoryIndex.from_artifact(mem, cfg.localize.lagmemo)
        index.query(queries[0])                                  # warm-up
        ts = []
        for q in queries:
            t = time.perf_counter()
            index.query(q, top_k=5)
            ts.append((time.perf_counter() - t) * 1e3)
        mem_mb = _mb(mem, ("features.zarr", "codebook.parquet", "decoder.zarr"))
        out[quantizer] = {
            "memory_key": mem.key,
            "latency_ms_median": round(statistics.median(ts), 4),
            "latency_ms_p95": round(float(np.percentile(ts, 95)), 4),
            "n_queries": len(ts),
            "storage_mb_memory": round(mem_mb, 3),
            "storage_mb_memory_with_ply": round(float(mem.manifest.get("size_bytes", 0)) / 2**20, 3),
            "storage_mb_gaussians_zarr": round(_mb(rec, ("gaussians.zarr",)), 3),
            "build_s": round(float(mem.manifest.get("wall_seconds", mem.manifest.get("seconds", float("nan"))) or float("nan")), 2),
            "phases_s": mem.attrs.get("timings", {}),
            "counts": mem.attrs.get("counts", {}),
            "run_s": round(time.perf_counter() - t0, 2),
        }
    return out


def main(quick: bool = False, results_dir: Path | None = None) -> str:
    overrides = ["scene=tiny", "memory=fast", "recon=fast"] if quick else ["scene=demo"]
    res = measure(overrides, n_queries=50 if quick else 200)
    res["quick"] = quick
    out_dir = bench_results(results_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "memory.json").write_text(json.dumps(res, indent=2, sort_keys=True))
    scene = overrides[0].split("=")[1]
    lines = [f"## Language memory ({scene}{', quick' if quick else ''})", "",
             "| quantizer | query median ms (p95) | memory MB (+ply) | gaussians.zarr MB | build s | entries kept |",
             "|---|---|---|---|---|---|"]
    for q in ("codebook", "autoencoder"):
        r = res[q]
        lines.append(f"| {q} | {r['latency_ms_median']:.3f} ({r['latency_ms_p95']:.3f}) | {r['storage_mb_memory']:.2f} "
                     f"({r['storage_mb_memory_with_ply']:.2f}) | {r['storage_mb_gaussians_zarr']:.2f} | {r['build_s']} | "
                     f"{r['counts'].get('entries_kept', '-')} |")
    cb = res["codebook"]
    total = cb["storage_mb_memory"] + cb["storage_mb_gaussians_zarr"]
    lines += ["", f"Targets: query median < {LATENCY_TARGET_MS} ms (codebook: {cb['latency_ms_median']:.3f} ms, "
              f"{'met' if cb['latency_ms_median'] < LATENCY_TARGET_MS else 'NOT met'}); memory incl. Gaussians "
              f"< {STORAGE_TARGET_MB} MB ({total:.2f} MB, {'met' if total < STORAGE_TARGET_MB else 'NOT met'}). "
              "Latency excludes the goal encoder. Build phases (s): "
              + ", ".join(f"{k} {v}" for k, v in cb["phases_s"].items()) + "."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    import sys

    print(main(quick="--quick" in sys.argv))
