"""Calibration of the simulated VLM sensor: the numbers of the sensor card (docs/perception.md).

    .venv/bin/python -m pipeline.perception.calibrate [--scene demo] [--stride 2] [--out FILE] [overrides...]

Runs (or reuses) the ``explore`` stage of the scene, then measures the
configured ``sim_vlm`` sensor on **ground-truth instance masks** (one mask per
visible instance of at least ``--min-px`` pixels, every ``--stride``-th frame),
so the numbers describe the sensor alone, not the segmenter:

* zero-shot category top-1 (and top-5): each object mask's feature against the
  text embeddings of every catalogue category name (the world catalogue plus the
  scene's categories, structure included); objects = non-structure instances;
* instance retrieval: leave-one-out nearest neighbour among all other object
  observations; correct when the nearest one shows the same instance; also
  within category (gallery = observations of the other instances of the same
  category plus the other views of the same instance);
* both by mask size (fraction of the image).

It never looks at any method's score: calibrate the sensor here, before any
method comparison. Extra arguments are Hydra overrides (e.g.
``perception.sim_vlm.base_noise=0.6``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

SIZE_BINS = (0.0, 0.005, 0.02, 0.08, 1.01)   # mask area as a fraction of the image


def gt_masks(instance: np.ndarray, min_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Instance buffer [H, W] -> (labels [H, W] int16 one mask per instance >= min_px, instance id per label)."""
    ids, inv, counts = np.unique(instance.reshape(-1), return_inverse=True, return_counts=True)
    keep = (ids >= 0) & (counts >= min_px)
    new = np.full(len(ids), -1, np.int64)
    new[keep] = np.arange(int(keep.sum()))
    return new[inv].reshape(instance.shape).astype(np.int16), ids[keep]


def segment_masks(rgb: np.ndarray, depth: np.ndarray, instance: np.ndarray, segmenter, min_px: int,
                  purity: float) -> tuple[np.ndarray, np.ndarray]:
    """The classical segmenter's masks of a training view, each labelled by its majority instance:
    (labels [H, W] int16 0..K-1, instance id [K]). A mask is kept when it has at least ``min_px`` pixels
    and at least ``purity`` of them belong to that instance (ground truth labels the masks only)."""
    seg, _ = segmenter.segment_with_scores(rgb, depth)
    M = int(seg.max()) + 1 if seg.size else 0
    labels = np.full(seg.shape, -1, np.int16)
    ids = []
    for m in range(M):
        sel = seg == m
        n = int(sel.sum())
        if n < int(min_px):
            continue
        iv = instance[sel]
        iv = iv[iv >= 0]
        if not len(iv):
            continue
        u, c = np.unique(iv, return_counts=True)
        if c.max() / n >= float(purity):
            labels[sel] = len(ids)
            ids.append(int(u[int(np.argmax(c))]))
    return labels, np.asarray(ids, np.int64)


def catalogue_names(instances) -> list[str]:
    names = set(map(str, instances["category"]))
    try:
        from pipeline.world.catalogue import CATEGORIES

        names |= set(CATEGORIES)
    except ImportError:
        pass
    return sorted(names)


def measure(frames_rgb, frames_depth, frames_inst, instances, encoder, stride: int = 2, min_px: int = 20,
            progress: bool = True) -> dict:
    """Sensor metrics on GT instance masks (see the module doc). Returns a JSON-able dict."""
    from tqdm import tqdm

    cats = catalogue_names(instances)
    T = encoder.encode_text(cats)                                      # [C, D]
    cat_of = dict(zip(np.asarray(instances["instance_id"]).tolist(), map(str, instances["category"])))
    struct = dict(zip(np.asarray(instances["instance_id"]).tolist(),
                      np.asarray(instances["is_structure"], bool).tolist() if "is_structure" in instances
                      else [False] * len(instances)))
    feats, inst_ids, areas = [], [], []
    F = frames_inst.shape[0]
    for i in tqdm(range(0, F, stride), desc="calibrate", unit="frame", disable=not progress):
        inst = np.asarray(frames_inst[i])
        lab, ids = gt_masks(inst, min_px)
        if len(ids) == 0:
            continue
        d = np.asarray(frames_depth[i], np.float32)
        f = encoder.encode_masks(np.asarray(frames_rgb[i]), lab, instance=inst, depth=d)
        feats.append(f); inst_ids.append(ids)
        areas.append(np.bincount(lab[lab >= 0].astype(np.int64), minlength=len(ids)) / lab.size)
    X = np.concatenate(feats)
    ids = np.concatenate(inst_ids)
    area = np.concatenate(areas)
    true = np.array([cats.index(cat_of[int(k)]) for k in ids])
    is_obj = ~np.array([struct[int(k)] for k in ids])
    S = X @ T.T
    top1 = S.argmax(1) == true
    rank = (S > S[np.arange(len(S)), true][:, None]).sum(1)
    top5 = rank < 5

    # instance retrieval among object observations (leave-one-out)
    Xo, io, ao = X[is_obj], ids[is_obj], area[is_obj]
    co = np.array([cat_of[int(k)] for k in io])
    G = Xo @ Xo.T
    np.fill_diagonal(G, -np.inf)
    has_other_view = np.array([(io == k).sum() > 1 for k in io])
    nn = G.argmax(1)
    retr = (io[nn] == io) & has_other_view
    # within category: only observations whose category has >= 2 instances in view and another view of itself
    wc_ok = np.array([has_other_view[j] and len(np.unique(io[co == co[j]])) > 1 for j in range(len(io))])
    Gc = np.where(co[:, None] == co[None, :], G, -np.inf)
    wc = io[Gc.argmax(1)] == io
    chance_wc = np.array([1.0 / len(np.unique(io[co == co[j]])) for j in range(len(io))])

    def by_size(correct, a, valid=None):
        rows = []
        valid = np.ones(len(a), bool) if valid is None else valid
        for lo, hi in zip(SIZE_BINS[:-1], SIZE_BINS[1:]):
            sel = valid & (a >= lo) & (a < hi)
            rows.append({"area_frac": [lo, min(hi, 1.0)], "n": int(sel.sum()),
                         "acc": float(correct[sel].mean()) if sel.any() else None})
        return rows

    return {
        "catalogue_size": len(cats), "frames_used": len(feats), "stride": stride, "min_px": min_px,
        "n_masks": int(len(X)), "n_object_masks": int(is_obj.sum()),
        "zero_shot_top1_objects": float(top1[is_obj].mean()),
        "zero_shot_top5_objects": float(top5[is_obj].mean()),
        "zero_shot_top1_all": float(top1.mean()),
        "zero_shot_chance": 1.0 / len(cats),
        "instance_retrieval_top1": float(retr[has_other_view].mean()) if has_other_view.any() else None,
        "instance_retrieval_n": int(has_other_view.sum()),
        "within_category_retrieval_top1": float(wc[wc_ok].mean()) if wc_ok.any() else None,
        "within_category_chance": float(chance_wc[wc_ok].mean()) if wc_ok.any() else None,
        "within_category_n": int(wc_ok.sum()),
        "zero_shot_by_size": by_size(top1[is_obj], area[is_obj]),
        "retrieval_by_size": by_size(retr, ao, has_other_view),
    }


def to_markdown(r: dict, scene: str) -> str:
    pct = (lambda x: "-" if x is None else f"{100 * x:.1f} %")
    lines = [
        f"Scene `{scene}`: {r['frames_used']} frames (stride {r['stride']}), {r['n_masks']} GT instance masks "
        f"({r['n_object_masks']} objects), catalogue of {r['catalogue_size']} categories.",
        "",
        "| metric | value |", "|---|---|",
        f"| zero-shot category top-1, objects | {pct(r['zero_shot_top1_objects'])} |",
        f"| zero-shot category top-5, objects | {pct(r['zero_shot_top5_objects'])} |",
        f"| zero-shot category top-1, all masks (incl. wall/floor/ceiling) | {pct(r['zero_shot_top1_all'])} |",
        f"| chance (1 / catalogue) | {pct(r['zero_shot_chance'])} |",
        f"| instance retrieval top-1 (n = {r['instance_retrieval_n']}) | {pct(r['instance_retrieval_top1'])} |",
        f"| within-category instance retrieval top-1 (n = {r['within_category_n']}) | "
        f"{pct(r['within_category_retrieval_top1'])} (chance {pct(r['within_category_chance'])}) |",
        "",
        "| mask area (fraction of image) | n | zero-shot top-1 | n | instance retrieval top-1 |",
        "|---|---|---|---|---|",
    ]
    for a, b in zip(r["zero_shot_by_size"], r["retrieval_by_size"]):
        lo, hi = a["area_frac"]
        lines.append(f"| {100 * lo:.1f}-{100 * hi:.1f} % | {a['n']} | {pct(a['acc'])} | {b['n']} | {pct(b['acc'])} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="demo")
    ap.add_argument("--stride", type=int, default=2, help="use every k-th explore frame")
    ap.add_argument("--min-px", type=int, default=20, help="smallest GT mask (pixels)")
    ap.add_argument("--out", default="", help="also write the numbers as JSON here")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. perception.sim_vlm.base_noise=0.6")
    a = ap.parse_args(argv)

    import torch

    from pipeline.perception import build_encoder, coerce_config
    from pipeline.runner import compose, run_target
    from omegaconf import OmegaConf

    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    cfg = compose([f"scene={a.scene}", *a.overrides])
    pcfg = coerce_config(OmegaConf.to_container(cfg.perception, resolve=True))
    if pcfg.encoder != "sim_vlm":
        print("calibrate measures the simulated sensor; add the override perception=sim "
              "(the learned default's card: python -m pipeline.perception.sensor_card)", file=sys.stderr)
    t0 = time.perf_counter()
    explore = run_target(cfg, "explore")["explore"]
    fr = explore.zarr("frames")
    instances = explore.table("instances")
    enc = build_encoder(pcfg, instances=instances)
    r = measure(fr["rgb"], fr["depth"], fr["instance"], instances, enc, stride=a.stride, min_px=a.min_px,
                progress=bool(cfg.runtime.progress))
    r["scene"] = a.scene
    r["explore_key"] = explore.key
    r["sim_vlm"] = OmegaConf.to_container(OmegaConf.structured(pcfg.sim_vlm))
    r["seed"] = pcfg.seed
    r["seconds"] = round(time.perf_counter() - t0, 1)
    print(to_markdown(r, a.scene))
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(r, fh, indent=2)
    return r


if __name__ == "__main__":
    main()
