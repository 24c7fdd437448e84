"""Perception benchmark.

Measured (library calls on the explore frames; the explore artifact itself comes from the
cache or is computed first and is not timed):

* the CPU perceive loop on the demo house: the default ``classical`` + ``tinyvlm`` and the
  gt-fed ablation ``sim`` + ``sim_vlm`` (target: under 2 minutes on 2 cores), sensor
  construction included;
* the all-MiniLM-L6-v2 text encoder (texts per second, batched and one at a time);
* open_clip ViT-B-16 mask throughput (masks per second) on CPU, and on CUDA in fp16 when a GPU
  is present. **Random weights** (no weights can be downloaded here): throughput does not depend
  on the weight values.

Quick mode: the ``tiny`` scene and fewer CLIP masks.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from pipeline.studies import bench_results

ROOT = Path(__file__).resolve().parents[1]


def _explore(scene: str):
    from pipeline.runner import compose, run_target

    cfg = compose([f"scene={scene}", "runtime.progress=false"])
    return run_target(cfg, "explore", report=lambda m: None)["explore"]


def _loop(explore, segmenter: str, encoder: str) -> dict:
    from pipeline.camera import Intrinsics
    from pipeline.perception import PerceptionConfig, build_encoder, build_segmenter
    from pipeline.perception.run import perceive

    fr = explore.zarr("frames")
    t0 = time.perf_counter()
    cfg = PerceptionConfig(segmenter=segmenter, encoder=encoder)
    gt = encoder == "sim_vlm" or segmenter == "sim"
    seg = build_segmenter(cfg, intrinsics=Intrinsics.from_dict(explore.attrs["intrinsics"]))
    enc = build_encoder(cfg, instances=explore.table("instances") if gt else None)
    t_build = time.perf_counter() - t0
    res = perceive(fr["rgb"], fr["depth"], fr["instance"] if gt else None, seg, enc, progress=False)
    total = time.perf_counter() - t0
    return {"segmenter": segmenter, "encoder": encoder, "frames": int(len(res.frames)),
            "masks": int(res.counts["masks"]), "build_s": round(t_build, 2), "segment_s": res.seconds["segment"],
            "encode_s": res.seconds["encode"], "total_s": round(total, 2),
            "frames_per_s": round(len(res.frames) / total, 1)}


def _text() -> dict:
    from pipeline.perception.text import MiniLMTextEncoder

    enc = MiniLMTextEncoder()
    words = [f"{c} {o}" for c in ("red", "blue", "green", "wooden") for o in ("chair", "sofa", "lamp", "bed")]
    texts = [f"benchmark {w} in room {k}" for k in range(8) for w in words]            # 128 new texts
    t0 = time.perf_counter()
    enc.encode_text(texts)
    batched = time.perf_counter() - t0
    singles = [f"benchmark single {w}" for w in words]                                   # 16 new texts
    t0 = time.perf_counter()
    for t in singles:
        enc.encode_text([t])
    single = (time.perf_counter() - t0) / len(singles)
    return {"texts": len(texts), "batched_texts_per_s": round(len(texts) / batched, 1),
            "single_text_ms": round(1000 * single, 2)}


def _clip(explore, n_masks: int, device: str) -> dict:
    import torch

    from pipeline.perception import PerceptionConfig, build_segmenter
    from pipeline.perception.clip import OpenClipEncoder
    from pipeline.perception.config import OpenClipConfig

    fr = explore.zarr("frames")
    seg = build_segmenter(PerceptionConfig(segmenter="sim"))
    enc = OpenClipEncoder(OpenClipConfig(model="ViT-B-16", batch_size=32), device=device, random_weights=True)
    enc.encode_crops(np.zeros((2, enc.size, enc.size, 3), np.uint8))            # warm-up
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    done, t_crop, t_net, i = 0, 0.0, 0.0, 0
    F = fr["rgb"].shape[0]
    while done < n_masks:
        k = (i * 7) % F
        rgb = np.asarray(fr["rgb"][k])
        lab = seg.segment(rgb, np.asarray(fr["depth"][k], np.float32), np.asarray(fr["instance"][k]))
        t0 = time.perf_counter()
        crops = enc.mask_crops(rgb, lab)
        t1 = time.perf_counter()
        enc.encode_crops(crops)
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        t_crop += t1 - t0
        t_net += time.perf_counter() - t1
        done += len(crops)
        i += 1
    return {"model": "ViT-B-16 (random weights)", "device": device, "fp16": bool(enc.dtype == torch.float16),
            "batch_size": 32, "masks": done, "masks_per_s": round(done / (t_crop + t_net), 2),
            "crop_ms_per_mask": round(1000 * t_crop / done, 2), "net_ms_per_mask": round(1000 * t_net / done, 2),
            "torch_threads": torch.get_num_threads()}


def main(quick: bool = False, results_dir: Path | None = None) -> str:
    import torch

    scene = "tiny" if quick else "demo"
    explore = _explore(scene)
    loops = [_loop(explore, "classical", "tinyvlm"), _loop(explore, "sim", "sim_vlm")]
    text = _text()
    clips = [_clip(explore, 32 if quick else 128, "cpu")]
    if torch.cuda.is_available():
        clips.append(_clip(explore, 256 if quick else 2048, "cuda"))
    out = {"scene": scene, "quick": quick, "loops": loops, "text": text, "open_clip": clips}
    out_dir = bench_results(results_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "perception.json").write_text(json.dumps(out, indent=2))

    lines = [f"## Perception ({scene} house{', quick' if quick else ''})", "",
             "| segmenter + encoder | frames | masks | build s | segment s | encode s | total s | frames/s |",
             "|---|---|---|---|---|---|---|---|"]
    for r in loops:
        lines.append(f"| {r['segmenter']} + {r['encoder']} | {r['frames']} | {r['masks']} | {r['build_s']} | "
                     f"{r['segment_s']} | {r['encode_s']} | {r['total_s']} | {r['frames_per_s']} |")
    lines += ["", f"Text encoder (all-MiniLM-L6-v2, plain PyTorch): {text['batched_texts_per_s']} texts/s batched, "
              f"{text['single_text_ms']} ms for one text.", "",
              "| open_clip | device | fp16 | masks | masks/s | crop ms/mask | network ms/mask |", "|---|---|---|---|---|---|---|"]
    for c in clips:
        lines.append(f"| {c['model']} | {c['device']} ({c['torch_threads']} threads) | {c['fp16']} | {c['masks']} | "
                     f"{c['masks_per_s']} | {c['crop_ms_per_mask']} | {c['net_ms_per_mask']} |")
    lines += ["", "open_clip throughput uses random weights (none can be downloaded here); speed does not depend "
              "on the weight values."]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main(quick=False))
