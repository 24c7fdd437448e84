"""Why LagMemo ranks a target too low: a dev-house diagnosis of its misses.

``python -m pipeline.eval.diagnose [houses=2,3,4] [out=DIR] [overrides ...]`` (``make diagnose``) runs
``score`` on each dev house (the study houses of ``conf/tune/lagmemo.yaml`` unless ``houses=`` is given;
test houses are refused), rebuilds the house's memory in process to recover what the artifacts do not
keep (which mask each entry was associated with; the rebuild must reproduce the stored entries bit for
bit, or the diagnosis stops), and describes every goal LagMemo missed. This reads ground truth (instance
buffers, instance ids): it is a scorer-side analysis and feeds nothing back into any method.

Definitions (all per missed goal; ``T`` = the goal's target instances):

* **Gaussian labels.** Each Gaussian gets the instance whose pixels receive most of its compositing weight
  over the association views (the explore instance buffer at the memory resolution); -1 if never seen.
* **Main entry** ``e*``: the codebook entry holding the most Gaussians labelled ``T``. ``coverage`` = its
  share of the target's Gaussians; ``purity`` = the share of its own Gaussians labelled ``T``; the rest is
  split into ``structure`` (floor, wall, ceiling), ``other objects`` and ``unseen``.
* **Target masks**: perceived masks of the association views whose pixels are at least ``mask_purity``
  (0.5) one target instance. Each is ``to_main`` (accepted by ``e*``), ``to_other`` (accepted only by other
  entries) or ``unmatched``. ``language purity`` = the share of ``e*``'s accepted masks that are target masks
  (its language feature is their mean).
* **Ranks** (1 = most similar to the goal embedding, over the kept codebook rows): ``rank`` of ``e*``;
  ``oracle rank`` = the rank ``e*`` would get if its feature were the mean feature of the target masks
  (a perfect association with the same sensor).
* **Cause** (the first rule that holds, fixed before the diagnosis was run): ``segmentation`` (no target
  mask), ``dropped`` (``e*`` is not in the ranked codebook), ``sensor`` (oracle rank > top-k: even a
  perfect association ranks the target low), ``association`` (language purity < 0.5: the entry's feature
  is mostly other objects' masks), ``geometry`` (purity < 0.5: the entry mixes the target with its
  neighbours or structure), ``other``.

Writes ``diagnose_lagmemo.{json,md}``, a per-miss table ``diagnose_lagmemo.parquet`` and pictures of
typical misses in ``diagnose/`` under the artifact root's ``studies/`` folder (``out=DIR`` elsewhere,
``publish=true`` into ``benchmarks/results``; :mod:`pipeline.studies`).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tqdm import tqdm

from pipeline.errors import UserError
from pipeline.memory.data import resample_nearest
from pipeline.studies import OUT_USAGE, answer_help, split_opts, study_out

REPO = Path(__file__).resolve().parents[2]
CLI_OPTS = ("houses", "out", "publish")
USAGE = f"""usage: python -m pipeline.eval.diagnose [houses=2,3,4] [options] [hydra overrides ...]   (make diagnose ARGS='...')

Why LagMemo misses on the dev houses of conf/tune/lagmemo.yaml (reads ground truth: a scorer-side
analysis): per miss its cause, ranks and purities; writes diagnose_lagmemo.{{json,md,parquet}} and
pictures of typical misses in diagnose/.

options:
  houses=2,3       dev house seeds (default: the study's)
{OUT_USAGE}
"""
CAUSES = ("segmentation", "dropped", "sensor", "association", "geometry", "other")
MASK_PURITY = 0.5      # a mask "is" an instance when this share of its pixels are that instance
LOW_PURITY = 0.5       # below this, an entry (or its masks) is mostly something else
PICTURES_PER_CAUSE = 2


def gaussian_instances(cache, views, instance_at: dict[int, np.ndarray], n: int) -> np.ndarray:
    """[N] int64 ground-truth instance of each Gaussian by compositing-weight vote over ``views`` (-1 never seen).

    ``instance_at[frame]`` is the instance buffer [H, W] of a view's frame at the view's resolution.
    """
    keys, weights = [], []
    for v in views:
        w = cache.get(v)
        inst = instance_at[v.frame].reshape(-1)[w.pixel.numpy().astype(np.int64)]      # [M]
        ok = inst >= 0
        k = w.gaussian.numpy().astype(np.int64)[ok] * (1 << 20) + inst[ok]
        u, inv = np.unique(k, return_inverse=True)
        keys.append(u)
        weights.append(np.bincount(inv, weights=w.weight.numpy()[ok].astype(np.float64)))
    if not keys:
        return np.full(n, -1, np.int64)
    u, inv = np.unique(np.concatenate(keys), return_inverse=True)
    wsum = np.bincount(inv, weights=np.concatenate(weights))
    g, i = u >> 20, u & ((1 << 20) - 1)
    order = np.lexsort((-wsum, g))                      # per Gaussian, heaviest instance first
    first = order[np.r_[True, g[order][1:] != g[order][:-1]]]
    out = np.full(n, -1, np.int64)
    out[g[first]] = i[first]
    return out


def mask_instances(masks: pd.DataFrame, frames: np.ndarray, labels, instance) -> tuple[np.ndarray, np.ndarray]:
    """(instance [R], purity [R]) of every row of the perceive mask table: the ground-truth instance covering
    most of the mask's pixels and that share. ``labels`` [F, H, W] perceive mask ids per stored frame
    ``frames`` [F]; ``instance`` [T, H, W] explore instance buffers indexed by frame."""
    inst = np.full(len(masks), -1, np.int64)
    purity = np.zeros(len(masks))
    pos = {int(f): p for p, f in enumerate(frames)}
    row_of = {(int(f), int(m)): r for r, (f, m) in enumerate(zip(masks["frame"], masks["mask_id"]))}
    for f in np.unique(masks["frame"].to_numpy()):
        lab = np.asarray(labels[pos[int(f)]]).astype(np.int64).reshape(-1)
        gt = resample_nearest(np.asarray(instance[int(f)]), *np.asarray(labels[pos[int(f)]]).shape).reshape(-1)
        ok = (lab >= 0) & (gt >= 0)
        if not ok.any():
            continue
        k = lab[ok] * (1 << 20) + gt[ok]
        u, c = np.unique(k, return_counts=True)
        m, i = u >> 20, u & ((1 << 20) - 1)
        area = np.bincount(lab[lab >= 0])
        order = np.lexsort((-c, m))
        first = order[np.r_[True, m[order][1:] != m[order][:-1]]]
        for mm, ii, cc in zip(m[first], i[first], c[first]):
            r = row_of.get((int(f), int(mm)))
            if r is not None:
                inst[r], purity[r] = ii, cc / max(area[mm], 1)
    return inst, purity


def cosine_ranks(emb: np.ndarray, feats: np.ndarray) -> np.ndarray:
    """1-based rank of every row of feats [E, D] by cosine with emb [D]."""
    f = feats / np.maximum(np.linalg.norm(feats, axis=1, keepdims=True), 1e-12)
    s = f @ (emb / max(np.linalg.norm(emb), 1e-12))
    rank = np.empty(len(s), np.int64)
    rank[np.argsort(-s, kind="stable")] = np.arange(1, len(s) + 1)
    return rank


def cause_of(r: dict, top_k: int) -> str:
    """The first rule of the module doc that holds for a diagnosed miss ``r``."""
    if r["n_target_masks"] == 0:
        return "segmentation"
    if r["main_entry"] < 0 or not r["main_kept"]:
        return "dropped"
    if r["oracle_rank"] > top_k:
        return "sensor"
    if r["language_purity"] < LOW_PURITY:
        return "association"
    if r["purity"] < LOW_PURITY:
        return "geometry"
    return "other"


def _rebuild(arts, cfg):
    """The house's memory rebuilt in process (with its association pairs), checked against the stored one."""
    from pipeline.memory.build import build_memory
    from pipeline.memory.data import load_inputs
    from pipeline.memory.render import WeightCache

    mcfg = cfg.memory
    if mcfg.quantizer != "codebook":
        raise UserError("diagnose: memory.quantizer=codebook only (the autoencoder ablation has no association)")
    inputs = load_inputs(arts["reconstruct"], arts["perceive"], arts["explore"], mcfg.views, mcfg.association)
    cache = WeightCache(inputs.gaussians, inputs.views, mcfg.render_backend, mcfg.views.min_weight)
    build = build_memory(inputs, mcfg, cache=cache)
    stored = np.asarray(arts["memory"].zarr("features")["entry"][:])
    if not np.array_equal(build.features["entry"], stored):
        raise UserError("diagnose: rebuilding the memory did not reproduce the stored entries; the memory artifact "
                        "was made under other numerics or code (rerun `make tune` / `make localize` first)")
    return inputs, cache, build


def diagnose_house(arts, cfg, top_k: int) -> tuple[list[dict], dict]:
    """Diagnosed misses of LagMemo on one house (dicts of the module doc) and what the pictures need."""
    from pipeline.baselines.vlmaps.io import fixed_list_to_numpy

    inputs, cache, build = _rebuild(arts, cfg)
    explore, perceive, goals_art, loc, score = (arts[n] for n in ("explore", "perceive", "goals", "localize", "score"))
    frames_z = explore.zarr("frames")
    instance = frames_z["instance"]
    instances = explore.table("instances")
    structure = set(instances.loc[instances["is_structure"].astype(bool), "instance_id"].astype(int))
    views = inputs.association_views
    h, w = views[0].labels.shape
    instance_at = {v.frame: resample_nearest(np.asarray(instance[v.frame]), h, w) for v in views}
    g_inst = gaussian_instances(cache, views, instance_at, inputs.gaussians.n)        # [N]
    masks = perceive.table("masks")
    mz = perceive.zarr("masks")
    m_inst, m_pur = mask_instances(masks, np.asarray(mz["frames"][:]), mz["labels"], instance)
    in_assoc = np.zeros(len(masks), bool)
    for v in views:
        in_assoc[v.rows.numpy()] = True
    entry = build.features["entry"].astype(np.int64)                                  # [N]
    assoc = build.association
    pe, pr = assoc.pair_entry.numpy(), assoc.pair_row.numpy()                          # [A]
    accepted = set(pr.tolist())                                                        # rows matched to any entry
    cb = build.codebook
    keep = np.asarray(cb.column("keep").to_numpy(zero_copy_only=False), bool)
    cb_entry = np.asarray(cb.column("entry").to_numpy()).astype(np.int64)[keep]
    cb_feat = fixed_list_to_numpy(cb.column("feature"))[keep].astype(np.float64)      # [E, D]
    pos_of = {int(e): i for i, e in enumerate(cb_entry)}
    mask_feats = np.stack(masks["feature"].to_numpy()).astype(np.float64)
    mask_feats /= np.maximum(np.linalg.norm(mask_feats, axis=1, keepdims=True), 1e-12)
    emb_t = loc.arrow("goal_embeddings")
    emb = dict(zip(emb_t.column("goal_id").to_pylist(), fixed_list_to_numpy(emb_t.column("embedding"))))
    goals = goals_art.table("goals").set_index("goal_id")
    per_goal = score.table("per_goal")
    lag = next((m for m in score.attrs.get("methods", []) if m.startswith("lagmemo")), "lagmemo")
    misses = per_goal[(per_goal["method"] == lag) & ~per_goal["success"].astype(bool)]
    fails = score.table("failures").set_index("goal_id") if (score.path / "failures.parquet").exists() else None
    rows, pics = [], {}
    n_g = np.bincount(entry[entry >= 0], minlength=int(entry.max()) + 1)
    for m in misses.itertuples():
        goal = goals.loc[m.goal_id]
        target = {int(i) for i in np.asarray(goal["instance_ids"]).reshape(-1)}
        tg = np.isin(g_inst, list(target))
        ent_t = entry[tg & (entry >= 0)]
        main = int(np.bincount(ent_t).argmax()) if len(ent_t) else -1
        r = {"goal_id": m.goal_id, "modality": m.modality, "query": str(goal["query"]),
             "split": str(goal.get("split", "")), "reason": str(fails.loc[m.goal_id, "reason"]) if fails is not None
             and m.goal_id in fails.index else "", "n_target_gaussians": int(tg.sum()), "main_entry": main,
             "main_kept": bool(main in pos_of)}
        own = entry == main
        lab = g_inst[own]
        n_own = max(int(own.sum()), 1)
        r["coverage"] = float((ent_t == main).sum() / max(len(ent_t), 1)) if main >= 0 else 0.0
        r["purity"] = float(np.isin(lab, list(target)).sum() / n_own) if main >= 0 else 0.0
        r["share_structure"] = float(np.isin(lab, list(structure)).sum() / n_own) if main >= 0 else 0.0
        r["share_unseen"] = float((lab < 0).sum() / n_own) if main >= 0 else 0.0
        r["share_other_objects"] = max(0.0, 1.0 - r["purity"] - r["share_structure"] - r["share_unseen"]) \
            if main >= 0 else 0.0
        tmask = in_assoc & np.isin(m_inst, list(target)) & (m_pur >= MASK_PURITY)       # [R]
        t_rows = np.flatnonzero(tmask)
        to_main = set(pr[pe == main].tolist()) if main >= 0 else set()
        r["n_target_masks"] = int(len(t_rows))
        r["to_main"] = int(sum(1 for x in t_rows if x in to_main))
        r["to_other"] = int(sum(1 for x in t_rows if x not in to_main and x in accepted))
        r["unmatched"] = int(len(t_rows) - r["to_main"] - r["to_other"])
        main_pairs = pr[pe == main] if main >= 0 else np.zeros(0, np.int64)
        r["main_masks"] = int(len(main_pairs))
        r["language_purity"] = float(tmask[main_pairs].mean()) if len(main_pairs) else 0.0
        e = np.asarray(emb[m.goal_id], np.float64)
        r["rank"] = int(cosine_ranks(e, cb_feat)[pos_of[main]]) if r["main_kept"] else -1
        if r["main_kept"] and len(t_rows):
            oracle = cb_feat.copy()
            oracle[pos_of[main]] = mask_feats[t_rows].mean(0)
            r["oracle_rank"] = int(cosine_ranks(e, oracle)[pos_of[main]])
        else:
            r["oracle_rank"] = -1
        r["n_entries_ranked"] = int(len(cb_entry))
        r["best_distance_m"] = float(m.best_distance_m)
        r["cause"] = cause_of(r, top_k)
        rows.append(r)
        pics[m.goal_id] = {"main": main, "target": target, "t_rows": t_rows, "main_pairs": main_pairs}
    ctx = {"inputs": inputs, "cache": cache, "entry": entry, "g_inst": g_inst, "m_inst": m_inst, "masks": masks,
           "frames": frames_z, "mz": mz, "pics": pics, "lag": lag, "pred": loc.table("predictions"),
           "map": explore.zarr("map"), "instances": instances,
           "pairs": (pe, pr), "mask_features": mask_feats, "codebook": cb,
           "silhouette": float(cfg.memory.association.entry_silhouette)}
    return rows, ctx


def picture(path: Path, row: dict, ctx: dict, dpi: int = 110) -> Path:
    """One miss: the frame with most target pixels (target outline, the main entry's silhouette, its masks),
    and a top-down view of the main entry's Gaussians with the target and LagMemo's top-5."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    pic = ctx["pics"][row["goal_id"]]
    views = ctx["inputs"].association_views
    target = sorted(pic["target"])
    h, w = views[0].labels.shape
    best, best_n = None, -1
    for v in views:
        gt = resample_nearest(np.asarray(ctx["frames"]["instance"][v.frame]), h, w)
        n = int(np.isin(gt, target).sum())
        if n > best_n:
            best, best_n = v, n
    gt = resample_nearest(np.asarray(ctx["frames"]["instance"][best.frame]), h, w)
    rgb = resample_nearest(np.moveaxis(np.asarray(ctx["frames"]["rgb"][best.frame]), -1, 0), h, w)
    rgb = np.moveaxis(rgb, 0, -1)
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.6))
    ax[0].imshow(rgb)
    ax[0].contour(np.isin(gt, target), levels=[0.5], colors="lime", linewidths=1.2)
    ax[0].set_title(f"frame {best.frame}: target (green)")
    ax[1].imshow(rgb, alpha=0.45)
    if pic["main"] >= 0:
        lab = torch.from_numpy((ctx["entry"] == pic["main"]).astype(np.int64) - 1)     # 0 = main entry, -1 other
        pix, _ = ctx["cache"].label_pairs(best, lab, 1, ctx["silhouette"])
        sil = np.zeros(h * w, bool)
        sil[pix.numpy()] = True
        ax[1].imshow(np.ma.masked_where(~sil.reshape(h, w), sil.reshape(h, w)), cmap="autumn", alpha=0.5)
        rows, t_rows = set(pic["main_pairs"].tolist()), set(pic["t_rows"].tolist())
        local = best.labels.numpy()
        for li, grow in enumerate(best.rows.numpy()):
            if grow in rows:
                colour = "lime" if grow in t_rows else "red"
                ax[1].contour(local == li, levels=[0.5], colors=colour, linewidths=1.0)
    ax[1].set_title("main entry silhouette (orange); its masks here:\ntarget (green) / other (red)", fontsize=9)
    mp = ctx["map"]
    nav = np.asarray(mp["navigable"][:])
    cell, (ox, oz) = float(mp.attrs["cell_m"]), mp.attrs["origin_xz"]
    gz, gx = nav.shape
    ax[2].imshow(nav, cmap="Greys", alpha=0.35, extent=(ox, ox + gx * cell, oz + gz * cell, oz))
    means = ctx["inputs"].gaussians.means.numpy()
    own = ctx["entry"] == pic["main"]
    tg = np.isin(ctx["g_inst"], target)
    ax[2].scatter(means[own & tg, 0], means[own & tg, 2], s=2, c="tab:green", label="main entry, target")
    ax[2].scatter(means[own & ~tg, 0], means[own & ~tg, 2], s=2, c="tab:red", label="main entry, other")
    inst = ctx["instances"].set_index("instance_id")
    for t in target:
        lo, hi = np.asarray(inst.loc[t, "box_min"]), np.asarray(inst.loc[t, "box_max"])
        ax[2].add_patch(plt.Rectangle((lo[0], lo[2]), hi[0] - lo[0], hi[2] - lo[2], fill=False, ec="lime", lw=1.5))
    pr = ctx["pred"]
    pr = pr[(pr["method"] == ctx["lag"]) & (pr["goal_id"] == row["goal_id"])]
    ax[2].scatter(pr["x"], pr["z"], marker="x", c="tab:blue", s=40, label="LagMemo top-5")
    ax[2].legend(fontsize=7, loc="best")
    ax[2].set_title("top-down (x, z)", fontsize=9)
    for a in ax:
        a.set_xticks([]), a.set_yticks([])
    fig.suptitle(f"house {row.get('house', '?')} {row['goal_id']} ({row['modality']}, {row['split']}): \"{row['query'][:70]}\"\n"
                 f"cause {row['cause']}: rank {row['rank']}, oracle rank {row['oracle_rank']}, purity "
                 f"{row['purity']:.2f}, language purity {row['language_purity']:.2f}, target masks "
                 f"{row['to_main']}/{row['to_other']}/{row['unmatched']} (main/other/none)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def summary_markdown(df: pd.DataFrame, houses: list[int], pngs: list[str], machine: str) -> str:
    """The diagnosis as markdown: cause table, the figures of the module doc, links to pictures."""
    ranked = df[df["reason"].str.startswith("ranked")]
    lines = ["## Why LagMemo ranks targets too low (`make diagnose`, dev houses)", "",
             f"Dev houses {houses}; {len(df)} LagMemo misses, {len(ranked)} of them ranked too low "
             "(`ranked_6_20` + `ranked_beyond_20`). Definitions: `pipeline/eval/diagnose.py`. "
             f"Run on {machine}.", "",
             "| cause (first rule that holds) | all misses | ranked too low | object | text | image |",
             "|---|---:|---:|---:|---:|---:|"]
    for c in CAUSES:
        sub, sr = df[df["cause"] == c], ranked[ranked["cause"] == c]
        mods = [int((sr["modality"] == m).sum()) for m in ("object", "text", "image")]
        lines.append(f"| {c} | {len(sub)} | {len(sr)} | " + " | ".join(map(str, mods)) + " |")

    def med(s):
        return f"{np.median(s):.2f}" if len(s) else "-"

    r = ranked
    ok = r[r["main_entry"] >= 0]
    tm = r["n_target_masks"].sum()
    lines += ["", "Ranked-too-low misses (medians over misses):", "",
              f"- main entry purity {med(ok['purity'])} (share of its Gaussians on the target); "
              f"{(ok['purity'] < LOW_PURITY).mean() * 100:.0f} % of them below {LOW_PURITY}. "
              f"Its other Gaussians: structure {med(ok['share_structure'])}, other objects "
              f"{med(ok['share_other_objects'])}, unseen {med(ok['share_unseen'])}.",
              f"- coverage {med(ok['coverage'])} (share of the target's Gaussians in the main entry).",
              f"- language purity {med(ok['language_purity'])} (share of the main entry's masks that are the "
              f"target's); {(ok['language_purity'] < LOW_PURITY).mean() * 100:.0f} % below {LOW_PURITY}.",
              f"- target masks: {tm} in all; to the main entry {r['to_main'].sum()}, to other entries "
              f"{r['to_other'].sum()}, unmatched {r['unmatched'].sum()}.",
              f"- rank of the main entry {med(ok.loc[ok['rank'] > 0, 'rank'])}; with a perfect association "
              f"(oracle rank) {med(ok.loc[ok['oracle_rank'] > 0, 'oracle_rank'])}; oracle rank within top-5 for "
              f"{(ok['oracle_rank'].between(1, 5)).mean() * 100:.0f} %.",
              "", "Pictures of typical misses (two per cause):", ""]
    lines += [f"- [{p}](diagnose/{p})" for p in pngs]
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    if answer_help(argv, USAGE):
        return 0

    from pipeline import runner
    from pipeline.eval.results import machine
    from pipeline.eval.tune import load_study
    from pipeline.world.splits import check_split

    opts, extra = split_opts(argv, CLI_OPTS)
    try:
        study = load_study("lagmemo")
        houses = [int(h) for h in opts["houses"].split(",")] if "houses" in opts else list(study["houses"])
        try:
            check_split(houses, "dev")
        except ValueError as e:
            raise UserError(f"diagnose: {e}; the diagnosis reads dev houses only") from e
        dest = study_out(opts, runner.compose([f"scene={study['scene']}", *extra]).paths.artifacts)
        out = dest.path
        t0 = time.perf_counter()
        rows, pngs = [], []
        pic_dir = out / "diagnose"
        pic_dir.mkdir(parents=True, exist_ok=True)
        for h in tqdm(houses, desc="diagnose"):
            cfg = runner.compose([f"scene={study['scene']}", f"scene.seed={h}", *extra, "runtime.progress=false"])
            runner.configure_threads(cfg)
            arts = runner.run_target(cfg, "score")
            hrows, ctx = diagnose_house(arts, cfg, int(cfg.eval.top_k))
            for r in hrows:
                r["house"] = int(h)
            rows += hrows
            for c in CAUSES:                       # the first miss of each cause, ranked-too-low ones first
                mine = sorted((r for r in hrows if r["cause"] == c), key=lambda r: not r["reason"].startswith("ranked"))
                if mine and sum(p.startswith(c + "_") for p in pngs) < PICTURES_PER_CAUSE:
                    name = f"{c}_house{h}_{mine[0]['goal_id']}.png"
                    picture(pic_dir / name, mine[0], ctx)
                    pngs.append(name)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    df = pd.DataFrame(rows)
    if df.empty:
        print("diagnose: LagMemo missed no goal on these houses")
        return 0
    md = summary_markdown(df, houses, pngs, machine())
    df.to_parquet(out / "diagnose_lagmemo.parquet", index=False)
    (out / "diagnose_lagmemo.md").write_text(md)
    counts = {c: int((df["cause"] == c).sum()) for c in CAUSES}
    (out / "diagnose_lagmemo.json").write_text(json.dumps({
        "houses": houses, "overrides": extra, "n_misses": int(len(df)), "causes": counts,
        "causes_ranked_too_low": {c: int(((df["cause"] == c) & df["reason"].str.startswith("ranked")).sum())
                                  for c in CAUSES},
        "pictures": pngs, "seconds": round(time.perf_counter() - t0, 1)}, indent=1))
    print(md)
    print(f"written: {out / 'diagnose_lagmemo.md'} (.json, .parquet; pictures in {pic_dir})"
          f"{' [published]' if dest.publish else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
