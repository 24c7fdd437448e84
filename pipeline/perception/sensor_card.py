"""Sensor card of a vision-language encoder, measured on ground-truth instance masks of whole houses.

    .venv/bin/python -m pipeline.perception.sensor_card [--split test] [--seeds 1000 1001 1002]
        [--encoders tinyvlm sim_vlm] [--stride 2] [--out FILE] [hydra overrides ...]

(``make sensor-card``). For every house seed (checked against ``pipeline.world.splits``: the
card is measured on TEST houses; dev houses are for choosing settings) it runs or reuses the
``explore`` and ``goals`` stages of ``scene=demo scene.seed=<seed>``, cuts one mask per visible
instance of at least ``--min-px`` pixels from every ``--stride``-th frame (the instance buffer
serves the measurement only; the encoders under test see pixels, except ``sim_vlm``, which is
ground-truth-fed by design) and reports, per encoder:

* single-view zero-shot category top-1 / top-5 of object masks against the text embeddings of
  the world catalogue (57 categories + wall, floor, ceiling), by mask size and by mean depth;
* instance retrieval (leave-one-out nearest other observation in the same house: same
  instance?), overall and within category;
* view averaging: zero-shot top-1 of the mean feature of n = 1, 3, 10 random views of the
  instances with at least 10 views (5 draws each), and of the mean of all views of every instance;
* image goals (the goals stage's image goals): the goal image's feature against the mean
  feature of every observed instance of the goal's category (chance = 1 / candidates);
* the most frequent category confusions (true -> predicted) of single object masks;
* encoder throughput (masks per second, on this machine's possibly shared cores).

It never reads a method's score: sensor settings are chosen from these metrics on dev houses.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import numpy as np

SIZE_BINS = (0.0, 0.005, 0.02, 0.08, 1.01)        # mask area, fraction of the image
DEPTH_BINS = (0.0, 1.5, 2.5, 3.5, 99.0)            # mean valid depth of the mask, metres
VIEW_COUNTS = (1, 3, 10)
DEFAULT_SEEDS = (1000, 1001, 1002)
MASK_WORDS = {"gt": "GT instance masks", "segmenter": "segmenter masks (labelled by their majority instance)"}                 # the first TEST houses (pipeline.world.splits)


def observations(rgb, depth, inst, encoder, stride: int, min_px: int, progress: bool = True,
                 segmenter=None, purity: float = 0.5) -> dict:
    """Encode GT instance masks of every ``stride``-th frame -> features [N, D], ids [N], area [N], depth [N]."""
    from tqdm import tqdm

    from pipeline.perception.calibrate import gt_masks, segment_masks
    from pipeline.perception.masks import mean_depth

    reads = getattr(encoder, "reads_instance_buffer", True)
    X, ids, area, dep = [], [], [], []
    t_enc, n = 0.0, 0
    for i in tqdm(range(0, inst.shape[0], stride), desc=f"card: {encoder.name}", disable=not progress):
        b = np.asarray(inst[i])
        if segmenter is None:
            lab, k = gt_masks(b, min_px)
        else:                               # the segmenter's masks, each scored as its majority instance
            lab, k = segment_masks(np.asarray(rgb[i]), np.asarray(depth[i], np.float32), b, segmenter, min_px, purity)
        if not len(k):
            continue
        d = np.asarray(depth[i], np.float32)
        t0 = time.perf_counter()
        X.append(encoder.encode_masks(np.asarray(rgb[i]), lab, instance=b if reads else None, depth=d))
        t_enc += time.perf_counter() - t0
        n += len(k)
        ids.append(k)
        area.append(np.bincount(lab[lab >= 0].astype(np.int64), minlength=len(k)) / lab.size)
        dep.append(mean_depth(lab, d, len(k)))
    return {"X": np.concatenate(X), "ids": np.concatenate(ids), "area": np.concatenate(area),
            "depth": np.concatenate(dep), "masks_per_s": n / max(t_enc, 1e-9)}


def _bins(correct, value, edges, key):
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (value >= lo) & (value < hi)
        rows.append({key: [lo, hi], "n": int(sel.sum()), "acc": float(correct[sel].mean()) if sel.any() else None})
    return rows


def house_metrics(obs: dict, instances, T: np.ndarray, cats: list[str], goal_feats: np.ndarray,
                  goal_targets: np.ndarray, rng: np.random.Generator, Tq: np.ndarray | None = None) -> dict:
    """Raw per-house counts (summed over houses by :func:`pool`). ``Tq``: the catalogue encoded by its query
    words (the synonym for the synonym split), for the per-split query-word top-1."""
    from pipeline.world.catalogue import split_of

    cat_of = dict(zip(np.asarray(instances["instance_id"]).tolist(), map(str, instances["category"])))
    struct = dict(zip(np.asarray(instances["instance_id"]).tolist(), np.asarray(instances["is_structure"], bool).tolist()))
    obj = ~np.array([struct[int(k)] for k in obs["ids"]])
    X, ids = obs["X"][obj], obs["ids"][obj]
    area, dep = obs["area"][obj], np.nan_to_num(obs["depth"][obj], nan=-1.0)   # no valid depth: in no bin
    true = np.array([cats.index(cat_of[int(k)]) for k in ids])
    S = X @ T.T
    pred = S.argmax(1)
    rank = (S > S[np.arange(len(S)), true][:, None]).sum(1)
    split = np.array([split_of(cats[t]) for t in true])
    pred_q = (X @ (T if Tq is None else Tq).T).argmax(1)
    co = np.array([cat_of[int(k)] for k in ids])
    G = X @ X.T
    np.fill_diagonal(G, -np.inf)
    other_view = np.array([(ids == k).sum() > 1 for k in ids])
    retr = ids[G.argmax(1)] == ids
    n_cat_inst = {c: len(np.unique(ids[co == c])) for c in set(co)}
    wc_ok = other_view & np.array([n_cat_inst[c] > 1 for c in co])
    wc = ids[np.where(co[:, None] == co[None, :], G, -np.inf).argmax(1)] == ids
    # view averaging
    uniq = np.unique(ids)
    views = {int(k): np.flatnonzero(ids == k) for k in uniq}
    tcat = {int(k): cats.index(cat_of[int(k)]) for k in uniq}
    mean_all = {k: X[v].mean(0) for k, v in views.items()}
    avg_all = [int((T @ m).argmax() == tcat[k]) for k, m in mean_all.items()]
    many = [k for k, v in views.items() if len(v) >= max(VIEW_COUNTS)]
    avg_n = {n: [int((T @ X[rng.choice(views[k], n, replace=False)].mean(0)).argmax() == tcat[k])
                 for k in many for _ in range(5)] for n in VIEW_COUNTS}
    avg_many_all = [int((T @ mean_all[k]).argmax() == tcat[k]) for k in many]
    # image goals among observed instances of the target's category
    g_ok, g_chance = [], []
    for f, t in zip(goal_feats, goal_targets):
        cand = [k for k in mean_all if cat_of[k] == cat_of[int(t)]]
        if int(t) not in mean_all:
            continue
        M = np.stack([mean_all[k] for k in cand])
        g_ok.append(int(cand[int((M @ f).argmax())] == int(t)))
        g_chance.append(1.0 / len(cand))
    conf = Counter((cats[a], cats[b]) for a, b in zip(true, pred) if a != b)
    return {"top1": (pred == true), "top5": rank < 5, "area": area, "depth": dep, "split": split,
            "top1_query_words": (pred_q == true),
            "retr": retr[other_view], "wc": wc[wc_ok], "wc_chance": [1.0 / n_cat_inst[c] for c in co[wc_ok]],
            "avg_all": avg_all, "avg_n": avg_n, "avg_many_all": avg_many_all, "goal": g_ok, "goal_chance": g_chance,
            "confusions": conf, "true_counts": Counter(cats[a] for a in true), "masks_per_s": obs["masks_per_s"]}


def pool(parts: list[dict]) -> dict:
    cat = (lambda k: np.concatenate([np.asarray(p[k], float) for p in parts]))
    top1 = cat("top1")
    splits = np.concatenate([np.asarray(p["split"], str) for p in parts])
    top1q = cat("top1_query_words")
    conf = sum((p["confusions"] for p in parts), Counter())
    true_counts = sum((p["true_counts"] for p in parts), Counter())
    mean = (lambda a: float(np.mean(a)) if len(a) else None)
    return {
        "n_object_masks": int(len(top1)),
        "zero_shot_top1": mean(top1), "zero_shot_top5": mean(cat("top5")),
        # per open-vocabulary split: catalogue names, and the catalogue by its query words
        "zero_shot_by_split": {sp: {"n": int((splits == sp).sum()), "top1": mean(top1[splits == sp]),
                                    "top1_query_words": mean(top1q[splits == sp])}
                               for sp in ("seen", "synonym", "unseen")},
        "zero_shot_by_size": _bins(top1, cat("area"), SIZE_BINS, "area_frac"),
        "zero_shot_by_depth": _bins(top1, cat("depth"), DEPTH_BINS, "depth_m"),
        "instance_retrieval_top1": mean(cat("retr")), "instance_retrieval_n": int(len(cat("retr"))),
        "within_category_retrieval_top1": mean(cat("wc")), "within_category_chance": mean(cat("wc_chance")),
        "within_category_n": int(len(cat("wc"))),
        "view_average": {str(n): mean(np.concatenate([np.asarray(p["avg_n"][n], float) for p in parts]))
                         for n in VIEW_COUNTS},
        "view_average_instances": int(sum(len(p["avg_many_all"]) for p in parts)),
        "view_average_all_views_many": mean(cat("avg_many_all")),
        "per_instance_mean_all": mean(cat("avg_all")), "n_instances": int(len(cat("avg_all"))),
        "image_goal_top1": mean(cat("goal")), "image_goal_chance": mean(cat("goal_chance")),
        "image_goal_n": int(len(cat("goal"))),
        "confusions": [{"true": a, "pred": b, "n": int(c), "frac_of_true": round(c / true_counts[a], 3)}
                       for (a, b), c in conf.most_common(10)],
        "masks_per_s": round(float(np.mean([p["masks_per_s"] for p in parts])), 1),
    }


def to_markdown(card: dict) -> str:
    pct = (lambda x: "-" if x is None else f"{100 * x:.1f} %")
    encs = list(card["encoders"])
    r = {e: card["encoders"][e] for e in encs}
    lines = [f"Houses {card['seeds']} ({card['split']} split), explore frames at stride {card['stride']}, "
             f"{MASK_WORDS[card.get('masks', 'gt')]} >= {card['min_px']} px; "
             f"catalogue of {card['catalogue_size']} categories "
             f"(chance {pct(1 / card['catalogue_size'])}).", "",
             "| metric | " + " | ".join(encs) + " |", "|---|" + "---|" * len(encs)]

    def row(name, f):
        lines.append(f"| {name} | " + " | ".join(f(r[e]) for e in encs) + " |")

    row("object masks", lambda x: str(x["n_object_masks"]))
    row("single-view zero-shot top-1", lambda x: pct(x["zero_shot_top1"]))
    row("single-view zero-shot top-5", lambda x: pct(x["zero_shot_top5"]))
    for i, b in enumerate(SIZE_BINS[:-1]):
        lo, hi = SIZE_BINS[i], min(SIZE_BINS[i + 1], 1.0)
        row(f"top-1, mask {100 * lo:.1f}-{100 * hi:.1f} % of image",
            lambda x, i=i: f"{pct(x['zero_shot_by_size'][i]['acc'])} (n {x['zero_shot_by_size'][i]['n']})")
    for i in range(len(DEPTH_BINS) - 1):
        lo, hi = DEPTH_BINS[i], DEPTH_BINS[i + 1]
        label = f"{lo:.1f}-{hi:.1f} m" if hi < 50 else f">= {lo:.1f} m"
        row(f"top-1, mean depth {label}",
            lambda x, i=i: f"{pct(x['zero_shot_by_depth'][i]['acc'])} (n {x['zero_shot_by_depth'][i]['n']})")
    row("instance retrieval top-1", lambda x: f"{pct(x['instance_retrieval_top1'])} (n {x['instance_retrieval_n']})")
    row("within-category instance retrieval top-1",
        lambda x: f"{pct(x['within_category_retrieval_top1'])} (chance {pct(x['within_category_chance'])})")
    for n in VIEW_COUNTS:
        row(f"top-1 of the mean of {n} view(s), instances with >= 10 views",
            lambda x, n=n: f"{pct(x['view_average'][str(n)])} (n {x['view_average_instances']})")
    row("top-1 of the mean of all views, instances with >= 10 views", lambda x: pct(x["view_average_all_views_many"]))
    row("top-1 of the mean of all views, every instance", lambda x: f"{pct(x['per_instance_mean_all'])} (n {x['n_instances']})")
    row("image goal -> target among same-category instances",
        lambda x: f"{pct(x['image_goal_top1'])} (chance {pct(x['image_goal_chance'])}, n {x['image_goal_n']})")
    for sp in ("seen", "synonym", "unseen"):
        row(f"top-1, {sp} categories (catalogue names / query words)",
            lambda x, sp=sp: (f"{pct(x['zero_shot_by_split'][sp]['top1'])} / "
                              f"{pct(x['zero_shot_by_split'][sp]['top1_query_words'])} (n {x['zero_shot_by_split'][sp]['n']})")
            if "zero_shot_by_split" in x else "-")
    row("encode throughput (masks/s, shared cores)", lambda x: str(x["masks_per_s"]))
    for e in encs:
        lines += ["", f"Top confusions of `{e}` (true -> predicted, count, share of the true category's masks): "
                  + "; ".join(f"{c['true']} -> {c['pred']} {c['n']} ({100 * c['frac_of_true']:.0f} %)"
                              for c in r[e]["confusions"])]
    return "\n".join(lines)


def measure(seeds: list[int], split: str, encoders: list[str], stride: int = 2, min_px: int = 20,
            overrides: list[str] | None = None, scene: str = "demo", progress: bool | None = None,
            masks: str = "gt") -> dict:
    """The card of ``encoders`` on houses ``seeds`` of ``scene`` (``overrides``: Hydra overrides for every
    house, e.g. another tinyvlm weights file); runs or reuses each house's ``explore`` and ``goals``.
    ``masks``: ``gt`` (one mask per ground-truth instance) or ``segmenter`` (the configured segmenter's
    masks, each labelled by its majority instance when at least half of its pixels are that instance)."""
    from omegaconf import OmegaConf

    from pipeline.perception import build_encoder, coerce_config
    from pipeline.perception.tinyvlm import catalogue
    from pipeline.runner import compose, run_target
    from pipeline.world.catalogue import query_name

    t0 = time.perf_counter()
    cats = catalogue()
    parts: dict[str, list] = {e: [] for e in encoders}
    keys = []
    for seed in seeds:
        cfg = compose([f"scene={scene}", f"scene.seed={seed}", *(overrides or [])])
        show = bool(cfg.runtime.progress) if progress is None else progress
        arts = run_target(cfg, "goals")
        arts.update(run_target(cfg, "explore"))
        ex, go = arts["explore"], arts["goals"]
        keys.append({"seed": seed, "explore": ex.key, "goals": go.key})
        fr, gi = ex.zarr("frames"), go.zarr("goal_images")
        instances, goals = ex.table("instances"), go.table("goals")
        img = goals[goals["modality"] == "image"]
        for e in encoders:
            pc = coerce_config({**OmegaConf.to_container(cfg.perception, resolve=True), "encoder": e})
            enc = build_encoder(pc, instances=instances if e == "sim_vlm" else None)
            reads = getattr(enc, "reads_instance_buffer", True)
            T = enc.encode_text(cats)
            Tq = enc.encode_text([query_name(c) for c in cats])
            seg = None
            if masks == "segmenter":
                from pipeline.camera import Intrinsics
                from pipeline.perception import build_segmenter

                intr = Intrinsics.from_dict(ex.attrs["intrinsics"]) if "intrinsics" in ex.attrs else None
                seg = build_segmenter(cfg.perception, intrinsics=intr)      # as the perceive stage builds it
            obs = observations(fr["rgb"], fr["depth"], fr["instance"], enc, stride, min_px, progress=show, segmenter=seg)
            gf = np.stack([enc.encode_image(np.asarray(gi["rgb"][int(i)]),
                                            instance=np.asarray(gi["instance"][int(i)]) if reads else None,
                                            depth=None)            # goal pictures are RGB only
                           for i in img["image_index"]]) if len(img) else np.zeros((0, enc.dim), np.float32)
            tg = np.array([int(list(t)[0]) for t in img["instance_ids"]], np.int64)
            parts[e].append(house_metrics(obs, instances, T, cats, gf, tg, np.random.default_rng(seed), Tq))
    return {"split": split, "seeds": list(seeds), "scene": scene, "masks": masks, "stride": stride, "min_px": min_px,
            "catalogue_size": len(cats), "houses": keys, "encoders": {e: pool(p) for e, p in parts.items()},
            "seconds": round(time.perf_counter() - t0, 1)}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", default="test", choices=("test", "dev"))
    ap.add_argument("--seeds", type=int, nargs="+", default=list(DEFAULT_SEEDS))
    ap.add_argument("--encoders", nargs="+", default=["tinyvlm", "sim_vlm"])
    ap.add_argument("--scene", default="demo", help="scene config of every house (its seed is replaced)")
    ap.add_argument("--masks", default="gt", choices=("gt", "segmenter"),
                    help="ground-truth instance masks, or the segmenter's masks labelled by their majority instance")
    ap.add_argument("--stride", type=int, default=2)
    ap.add_argument("--min-px", type=int, default=20)
    ap.add_argument("--out", default="")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides for every house, e.g. explore.max_steps=800")
    a = ap.parse_args(argv)

    import torch

    from pipeline.world.splits import check_split

    check_split(a.seeds, a.split)
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    card = measure(a.seeds, a.split, a.encoders, a.stride, a.min_px, a.overrides, a.scene, masks=a.masks)
    print(to_markdown(card))
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(card, fh, indent=2)
    return card


if __name__ == "__main__":
    main()
