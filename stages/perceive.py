"""Stage `perceive`: instance masks and one vision-language feature per mask, for every sampled frame.

Writes ``masks.zarr`` {labels [F', H, W] i16 (-1 = none), frames [F'] i32},
``masks.parquet`` {frame, mask_id, area, bbox, score, feature fixed_size_list<f16, D>},
``preview_<frame>.png`` pictures, and attrs ``dim``, ``encoder``, ``segmenter`` plus
input-handling counts (see pipeline/perception/run.py).
"""

from __future__ import annotations

import numpy as np
from omegaconf import OmegaConf

from pipeline.camera import Intrinsics
from pipeline.perception import build_encoder, build_segmenter, check_weights, coerce_config, reads_ground_truth
from pipeline.perception.config import validate_perception
from pipeline.perception.preview import nearest_names, render_preview, write_png
from pipeline.perception.run import check_inputs, perceive
from pipeline.runner import StageContext, StageSpec

SPEC = StageSpec(name="perceive", version=2, inputs=("explore",), config=("perception",))


def preflight(cfg) -> None:
    """Before any stage runs: valid perception values, and real backends' weights on disk."""
    validate_perception(cfg.perception)
    check_weights(OmegaConf.to_container(cfg.perception, resolve=True))


def external_files(cfg) -> list:
    """Local weight files of the real backends (SAM checkpoint, open_clip weights) enter the key."""
    return check_weights(OmegaConf.to_container(cfg.perception, resolve=True))


def _arr(group, name):
    return group[name] if name in group else None


def run(ctx: StageContext) -> dict:
    cfg = coerce_config(OmegaConf.to_container(ctx.cfg.perception, resolve=True))
    if cfg.device == "auto" and "runtime" in ctx.cfg:
        cfg.device = str(ctx.cfg.runtime.get("device", "auto"))
    explore = ctx.inputs["explore"]
    fr = explore.zarr("frames")
    rgb, depth, inst = _arr(fr, "rgb"), _arr(fr, "depth"), _arr(fr, "instance")
    check_inputs(rgb, depth, inst, cfg.segmenter, cfg.encoder)   # fail before loading any model
    # ground truth (instance buffer, instances table) only for the gt-fed ablation backends sim / sim_vlm
    gt = reads_ground_truth(cfg.segmenter, cfg.encoder)
    instances = None
    if gt and (explore.path / "instances.parquet").exists():
        instances = explore.table("instances")
    intr = Intrinsics.from_dict(explore.attrs["intrinsics"]) if "intrinsics" in explore.attrs else None
    segmenter = build_segmenter(cfg, intrinsics=intr)
    encoder = build_encoder(cfg, instances=instances)

    res = perceive(rgb, depth, inst if gt else None, segmenter, encoder, frame_stride=cfg.frame_stride,
                   progress=ctx.progress)
    ctx.out.write_arrays("masks", {"labels": res.labels, "frames": res.frames})
    ctx.out.write_table("masks", res.table)

    # previews: evenly spaced processed frames, masks named by the nearest catalogue category
    n_prev = min(cfg.preview.n_frames, len(res.frames))
    previews = []
    if n_prev > 0:
        if instances is not None:
            cats = sorted(set(map(str, instances["category"])))
        elif (explore.path / "instances.parquet").exists():   # procedural: the world's vocabulary, unread table
            from pipeline.perception.tinyvlm import catalogue

            cats = catalogue()
        else:
            cats = list(cfg.preview.categories)
        temb = encoder.encode_text(cats)
        for j in np.unique(np.linspace(0, len(res.frames) - 1, n_prev).round().astype(int)):
            f = int(res.frames[j])
            names = nearest_names(res.features[j], temb, cats)
            name = f"preview_{f:05d}.png"
            write_png(ctx.out.file(name), render_preview(np.asarray(rgb[f]), res.labels[j], names,
                                                          scale=cfg.preview.scale))
            previews.append(name)

    ctx.out.attrs.update({
        "dim": int(encoder.dim), "encoder": encoder.name, "segmenter": segmenter.name,
        "frame_stride": int(cfg.frame_stride), "counts": res.counts, "seconds": res.seconds,
        "previews": previews,
    })
    c = res.counts
    return {"frames": c["frames_processed"], "masks": c["masks"],
            "masks_per_frame": round(c["masks"] / max(c["frames_processed"], 1), 2),
            "skipped": c["skipped_corrupt"] + c["skipped_empty"], **res.seconds}
