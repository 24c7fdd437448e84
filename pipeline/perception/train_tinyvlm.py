"""Training of the tinyvlm image tower (locked-text contrastive, LiT-style) on TRAIN-split houses.

    .venv/bin/python -m pipeline.perception.train_tinyvlm [--out FILE] [key=value ...]

(``make train-sensor``). Keys are :class:`~pipeline.perception.config.TinyVLMTrainConfig`
fields; defaults in ``conf/perception/train/tinyvlm.yaml``.

Data (ground truth is allowed here, and only here): ``n_houses`` procedural houses with the
first train seeds of ``pipeline.world.splits.SPLITS["train"]``, built with the demo scene's
parameters. Per house, ``views_per_house`` views from random navigable positions (random yaw,
pitch drawn from ``pitch_deg``) give one sample per ground-truth instance mask of at least
``min_px`` pixels (the masked crop of ``tinyvlm.prepare_masks``); ``goal_views_per_house``
goal-style views of random targets (``pipeline.world.goals.find_viewpoint``) give one
whole-image sample each from its RGB alone (no depth, as image goals at query time), labelled with the target. Every sample carries its instance
identity (house seed, instance id) and its caption fields (category, colour, material, room).
Held-out vocabulary: a caption never names a category of the catalogue's ``unseen``
split; such instances stay in the data (instance loss, and as images) but their captions say
``unseen_word`` ("object") instead (:func:`caption_fields`). The dev/test text goals are written in
another family (``pipeline.world.goals.TEXT_TEMPLATES``, attribute synonyms, relation phrasings).

Loss, per batch of ``batch_instances`` x ``batch_views`` samples (P instances, K views each):

* caption loss: each sample draws one of ``templates``; its logits are the cosine to every
  caption of that template in the caption bank (all captions of the data plus hard negatives:
  the same fields with the ``hard_negative_categories`` text-nearest other categories, and the
  same category in two other colours), times a learned logit scale; cross-entropy to its own
  caption. Text embeddings come from the frozen all-MiniLM-L6-v2.
* instance loss (weight ``instance_weight``): supervised contrastive over the batch, positives
  = other views of the same instance (goal views included), temperature ``instance_temperature``.

Options the sensor ladder measures (``conf/perception/ladder.yaml``): ``mask_source`` adds the classical
segmenter's own masks of the same views, each labelled by its majority instance (:func:`segment_masks`), so
training sees what inference sees; ``context`` adds an unmasked crop of the grown box (8 input channels);
``augment=strong`` adds colour, scale / shift and mask jitter (:func:`augment`); ``schedule=cosine`` and
``early_stop`` (the best epoch by the check set's top-1 is kept).

Writes the float16 weights and a JSON card (``<out>.json``: seeds, data size, seconds, sha256,
the figures on the fixed check set of :func:`check_set`).
"""

from __future__ import annotations

import argparse
import json
import re
import time

import numpy as np
import torch
from tqdm import tqdm

from pipeline.perception.calibrate import segment_masks
from pipeline.perception.config import TinyVLMTrainConfig
from pipeline.perception.tinyvlm import ImageTower, catalogue, embed, prepare_image, prepare_masks, save_tower, to_tensors

DEFAULT_OUT = "pipeline/perception/weights/tinyvlm.pt"
CHOICES_SCHEDULE = ("onecycle", "cosine")
COSINE_WARMUP = 0.05          # share of the steps the cosine schedule warms up over (part of its definition)
CHOICES_AUGMENT = ("basic", "strong")
CHOICES_MASKS = ("gt", "segmenter", "both")
YAML = "conf/perception/train/tinyvlm.yaml"


def load_config(overrides: list[str] | None = None) -> TinyVLMTrainConfig:
    from omegaconf import OmegaConf

    from pipeline.config import resolve_path
    from pipeline.errors import UserError

    try:
        node = OmegaConf.merge(OmegaConf.structured(TinyVLMTrainConfig), OmegaConf.load(resolve_path(YAML)),
                               OmegaConf.from_dotlist(list(overrides or [])))
        tc = OmegaConf.to_object(node)
    except Exception as e:
        raise UserError(f"bad tinyvlm training config: {e}; keys: pipeline/perception/config.py "
                        "TinyVLMTrainConfig") from None
    for key, ok in (("schedule", CHOICES_SCHEDULE), ("augment", CHOICES_AUGMENT), ("mask_source", CHOICES_MASKS)):
        if str(getattr(tc, key)) not in ok:
            raise UserError(f"tinyvlm training: {key}={getattr(tc, key)!r} is not one of {', '.join(ok)}")
    return tc


def room_type(room: str) -> str:
    return re.sub(r"\s+\d+$", "", str(room))


def _scene():
    from pipeline.world.config import SceneConfig

    return SceneConfig()            # the demo house's parameters (dataclass defaults = conf/scene/demo.yaml)


def render_views(seed: int, tc: TinyVLMTrainConfig, views: int, goal_views: int) -> dict:
    """The rendered frames of one training house (ground truth included: this is the training data).

    ``views``: [(rgb [H, W, 3] u8, depth [H, W] m, instance [H, W] i32)] from random navigable positions;
    ``goals``: [(rgb, target instance id)] goal-style pictures; ``fields``: instance id -> caption fields.
    """
    from pipeline.camera import look_at
    from pipeline.world.goals import AGENT_RADIUS_M, NOT_TARGETS, find_viewpoint
    from pipeline.world.house import generate_house
    from pipeline.world.render import Renderer, camera_intrinsics

    scene = _scene()
    house = generate_house(scene, seed=seed)
    renderer = Renderer.from_house(house)
    nav = house.navigable(AGENT_RADIUS_M)
    cam = scene.camera
    intr = camera_intrinsics(cam)
    rng = np.random.default_rng([int(tc.seed), int(seed)])
    rr, cc = np.nonzero(nav)
    xs, zs = house.grid.to_world(rr, cc)
    out = {"seed": int(seed), "views": [], "goals": [], "intrinsics": intr,
           "fields": {int(i.instance_id): (i.category, i.colour, i.material, room_type(i.room)) for i in house.instances}}
    for _ in range(views):
        j = int(rng.integers(len(xs)))
        yaw, pitch = rng.uniform(0, 2 * np.pi), np.deg2rad(float(rng.choice(tc.pitch_deg)))
        eye = np.array([xs[j], house.floor_y + cam.height_m, zs[j]])
        d = np.array([np.cos(yaw) * np.cos(pitch), np.sin(pitch), np.sin(yaw) * np.cos(pitch)])
        fr = renderer.render(look_at(eye, eye + d), intr, (cam.depth_min, cam.depth_max))
        out["views"].append((fr.rgb, fr.depth, fr.instance))
    targets = [i for i in house.instances if not i.is_structure and i.category not in NOT_TARGETS
               and float(np.max(i.box_max - i.box_min)) >= 0.15]
    for t in rng.permutation(len(targets))[:goal_views]:
        view = find_viewpoint(house, renderer, nav, targets[int(t)], scene, rng)
        if view is not None:
            out["goals"].append((view[1].rgb, int(targets[int(t)].instance_id)))
    return out


def samples_from_views(rendered: dict, tc: TinyVLMTrainConfig, segmenter=None) -> dict:
    """Samples of one house's frames: crops [N, S, S, C] u8, geom [N, 9], gid [N] i64, goal [N] bool, fields.

    ``tc.mask_source``: ``gt`` (one mask per ground-truth instance of >= ``min_px`` pixels), ``segmenter``
    (the classical segmenter's own masks, :func:`segment_masks`; ``segmenter`` required) or ``both``.
    """
    from pipeline.perception.calibrate import gt_masks

    seed, fields = int(rendered["seed"]), rendered["fields"]
    C = 8 if float(tc.context) > 0 else 4
    out = {"crops": [], "geom": [], "gid": [], "goal": [], "fields": []}

    def add(crops, geom, ids, goal):
        out["crops"].append(crops); out["geom"].append(geom)
        out["gid"] += [seed * 10_000 + int(k) for k in ids]
        out["goal"] += [goal] * len(ids)
        out["fields"] += [fields[int(k)] for k in ids]

    sources = {"gt": ("gt",), "segmenter": ("segmenter",), "both": ("gt", "segmenter")}[str(tc.mask_source)]
    for rgb, depth, inst in rendered["views"]:
        for src in sources:
            if src == "gt":
                lab, ids = gt_masks(inst, tc.min_px)
            else:
                lab, ids = segment_masks(rgb, depth, inst, segmenter, tc.min_px, tc.segment_purity)
            if len(ids):
                add(*prepare_masks(rgb, lab, depth, tc.crop_size, tc.crop_margin, float(tc.context)), ids, False)
    for rgb, target in rendered["goals"]:
        # RGB only, as image goals are encoded at query time (tinyvlm module doc)
        add(*prepare_image(rgb, None, tc.crop_size, float(tc.context)), [target], True)
    n = len(out["gid"])
    return {"crops": np.concatenate(out["crops"]) if n else np.zeros((0, tc.crop_size, tc.crop_size, C), np.uint8),
            "geom": np.concatenate(out["geom"]) if n else np.zeros((0, 9), np.float32),
            "gid": np.asarray(out["gid"], np.int64), "goal": np.asarray(out["goal"], bool), "fields": out["fields"]}


def training_segmenter(tc: TinyVLMTrainConfig, intrinsics):
    """The inference segmenter (``perception`` defaults: the classical one) when ``mask_source`` needs it."""
    if str(tc.mask_source) == "gt":
        return None
    from pipeline.perception import build_segmenter

    return build_segmenter(None, intrinsics=intrinsics)


def render_samples(seed: int, tc: TinyVLMTrainConfig, views: int, goal_views: int, rendered: dict | None = None) -> dict:
    """Samples of one house (:func:`render_views` then :func:`samples_from_views`). ``rendered``: an optional
    dict owned by the caller that keeps each house's frames across calls with the same render settings."""
    key = (int(seed), int(views), int(goal_views), tuple(tc.pitch_deg), int(tc.seed))
    fr = rendered.get(key) if rendered is not None else None
    if fr is None:
        fr = render_views(seed, tc, views, goal_views)
        if rendered is not None:
            rendered[key] = fr
    return samples_from_views(fr, tc, training_segmenter(tc, fr["intrinsics"]))


def build_dataset(seeds: list[int], tc: TinyVLMTrainConfig, views: int, goal_views: int,
                  progress: bool = True, rendered: dict | None = None) -> dict:
    parts = [render_samples(s, tc, views, goal_views, rendered)
             for s in tqdm(seeds, desc="tinyvlm: render", disable=not progress)]
    return {"crops": np.concatenate([p["crops"] for p in parts]), "geom": np.concatenate([p["geom"] for p in parts]),
            "gid": np.concatenate([p["gid"] for p in parts]), "goal": np.concatenate([p["goal"] for p in parts]),
            "fields": [f for p in parts for f in p["fields"]]}


def caption_fields(fields: tuple, unseen_word: str) -> tuple:
    """A sample's caption fields with an ``unseen``-split category replaced by ``unseen_word``: the
    held-out categories are never named in a training caption (their objects still appear, unnamed)."""
    from pipeline.world.catalogue import split_of

    return ((unseen_word,) + tuple(fields[1:])) if split_of(fields[0]) == "unseen" else tuple(fields)


def caption(template: str, fields: tuple) -> str:
    cat, colour, material, room = fields
    return " ".join(template.format(category=cat, colour=colour, material=material, room=room).split())


def bank_fields(fields: list[tuple], tc: TinyVLMTrainConfig, text) -> tuple[list[tuple], list[tuple], list[tuple]]:
    """(samples' caption fields, their distinct values, every field tuple of the caption bank): unseen
    categories renamed (:func:`caption_fields`), plus hard negatives (the same fields with the
    ``hard_negative_categories`` text-nearest other categories, and the same category in two other colours)."""
    from pipeline.world.catalogue import COLOURS

    fields = [caption_fields(f, tc.unseen_word) for f in fields]
    uniq = sorted(set(fields))
    cats = sorted({f[0] for f in uniq})
    ce = text.encode_text(cats)
    sim = ce @ ce.T
    np.fill_diagonal(sim, -np.inf)
    near = {c: [cats[j] for j in np.argsort(-sim[i])[:tc.hard_negative_categories]] for i, c in enumerate(cats)}
    rng = np.random.default_rng(int(tc.seed))
    colours = sorted(COLOURS)
    negs = set()
    for f in uniq:
        for c in near[f[0]]:
            negs.add((c,) + f[1:])
        if f[1]:
            for col in rng.choice([c for c in colours if c != f[1]], 2, replace=False):
                negs.add((f[0], str(col)) + f[2:])
    return fields, uniq, sorted(set(uniq) | negs)


def caption_strings(fields: list[tuple], tc: TinyVLMTrainConfig, text) -> list[list[str]]:
    """Per template, every caption string of the bank (what training ever shows the text tower)."""
    _, _, allf = bank_fields(fields, tc, text)
    return [sorted({caption(tpl, f) for f in allf}) for tpl in tc.templates]


def caption_bank(fields: list[tuple], tc: TinyVLMTrainConfig, text) -> tuple[list[torch.Tensor], np.ndarray, int]:
    """Per template: text embeddings [N_t, 384] of its captions (data + hard negatives); targets [N, T]."""
    fields, uniq, allf = bank_fields(fields, tc, text)
    banks, targets = [], np.zeros((len(fields), len(tc.templates)), np.int64)
    n_texts = 0
    for t, tpl in enumerate(tc.templates):
        strings = sorted({caption(tpl, f) for f in allf})
        index = {s: i for i, s in enumerate(strings)}
        by_f = {f: index[caption(tpl, f)] for f in uniq}
        targets[:, t] = [by_f[f] for f in fields]
        banks.append(torch.from_numpy(text.encode_text(strings)))
        n_texts += len(strings)
    return banks, targets, n_texts


def batches(gid: np.ndarray, P: int, K: int, rng: np.random.Generator) -> list[np.ndarray]:
    """One epoch of P x K batches: every instance once, with up to K of its samples."""
    order = np.argsort(gid, kind="stable")
    g = gid[order]
    starts = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
    ends = np.r_[starts[1:], len(g)]
    out, cur = [], []
    for k in rng.permutation(len(starts)):
        idx = order[starts[k]:ends[k]]
        cur.append(rng.choice(idx, min(K, len(idx)), replace=False))
        if len(cur) == P:
            out.append(np.concatenate(cur)); cur = []
    if cur:
        out.append(np.concatenate(cur))
    return out


def supcon(z: torch.Tensor, gid: torch.Tensor, temperature: float) -> torch.Tensor:
    """Supervised contrastive loss over a batch: positives = same ``gid``, self excluded."""
    s = z @ z.T / temperature
    eye = torch.eye(len(z), dtype=torch.bool)
    s = s.masked_fill(eye, -1e9)
    pos = (gid[:, None] == gid[None, :]) & ~eye
    has = pos.any(1)
    if not has.any():
        return z.sum() * 0
    logp = s - torch.logsumexp(s, dim=1, keepdim=True)
    return -((logp * pos).sum(1)[has] / pos.sum(1)[has]).mean()


def augment(x: torch.Tensor, g: torch.Tensor, gen: torch.Generator, tc: TinyVLMTrainConfig | None = None
            ) -> tuple[torch.Tensor, torch.Tensor]:
    """Random horizontal flip (crop and bbox centre) and brightness x U(0.85, 1.15) on RGB; with
    ``tc.augment == "strong"`` also per-channel colour gains x U(1 -/+ colour_jitter), a scale and shift
    jitter of the crop (zoom U(1 - scale_jitter, 1), shift up to the freed margin) and a one-pixel mask
    erosion or dilation with probability ``mask_morph`` each (an eroded mask also blacks the RGB it drops).
    x: [B, C, S, S] in 0..1 (channels 0-2 RGB, 3 mask, 4-7 the context crop when present)."""
    B = len(x)
    flip = torch.rand(B, generator=gen) < 0.5
    x = torch.where(flip[:, None, None, None], x.flip(3), x)
    g = g.clone()
    g[flip, 0] = -g[flip, 0]
    b = 0.85 + 0.3 * torch.rand(B, 1, 1, 1, generator=gen)
    strong = tc is not None and str(tc.augment) == "strong"
    if strong:
        cj = float(tc.colour_jitter)
        b = b * (1 - cj + 2 * cj * torch.rand(B, 3, 1, 1, generator=gen))
    rgb = [x[:, :3]] + ([x[:, 4:7]] if x.shape[1] >= 8 else [])
    rgb = [(c * b).clamp(0, 1) for c in rgb]
    x = torch.cat([rgb[0], x[:, 3:4]] + ([rgb[1], x[:, 7:8]] if len(rgb) > 1 else []), 1)
    if not strong:
        return x, g
    if float(tc.mask_morph) > 0:
        u = torch.rand(B, generator=gen)
        m = x[:, 3:4]
        ero = -torch.nn.functional.max_pool2d(-m, 3, 1, 1)
        dil = torch.nn.functional.max_pool2d(m, 3, 1, 1)
        pe = float(tc.mask_morph)
        e, d = (u < pe)[:, None, None, None], ((u >= pe) & (u < 2 * pe))[:, None, None, None]
        keep = torch.where(e, (ero > 0.5).float(), torch.ones_like(m))
        x = torch.cat([x[:, :3] * keep, torch.where(e, ero, torch.where(d, dil, m)), x[:, 4:]], 1)
    sj = float(tc.scale_jitter)
    if sj > 0:
        z = 1 - sj * torch.rand(B, generator=gen)                          # [B] zoom (< 1 = crop in)
        t = (1 - z)[:, None] * (2 * torch.rand(B, 2, generator=gen) - 1)   # [B, 2] shift within the margin
        theta = torch.zeros(B, 2, 3)
        theta[:, 0, 0], theta[:, 1, 1], theta[:, :, 2] = z, z, t
        grid = torch.nn.functional.affine_grid(theta, list(x.shape), align_corners=False)
        x = torch.nn.functional.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    return x, g


def train(data: dict, tc: TinyVLMTrainConfig, progress: bool = True) -> tuple[ImageTower, dict]:
    from pipeline.perception.text import MiniLMTextEncoder

    torch.manual_seed(int(tc.seed))
    gen = torch.Generator().manual_seed(int(tc.seed))
    rng = np.random.default_rng(int(tc.seed))
    text = MiniLMTextEncoder()
    banks, targets, n_texts = caption_bank(data["fields"], tc, text)   # unseen categories renamed there
    model = ImageTower(tc.width, text.dim, in_ch=8 if float(tc.context) > 0 else 4)
    scale = torch.nn.Parameter(torch.tensor(np.log(1 / 0.07), dtype=torch.float32))
    opt = torch.optim.AdamW(list(model.parameters()) + [scale], lr=tc.lr, weight_decay=tc.weight_decay)
    epochs = [batches(data["gid"], tc.batch_instances, tc.batch_views, rng) for _ in range(tc.epochs)]
    steps = sum(len(e) for e in epochs)
    if str(tc.schedule) == "cosine":
        warm = max(int(COSINE_WARMUP * steps), 1)

        def lr_factor(k: int) -> float:            # linear warm-up, then half a cosine down to 0
            return min((k + 1) / warm, 0.5 * (1 + np.cos(np.pi * min(k / max(steps, 1), 1.0))))

        sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_factor)
    else:
        sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=tc.lr, total_steps=max(steps, 1), pct_start=0.15)
    check = check_set(tc) if int(tc.early_stop) > 0 else None        # early stop on the check seed
    best = (-1.0, None, 0)                                           # (check top-1, state, epoch)
    history: list[float] = []                                        # check top-1 after each epoch
    cat_emb = text.encode_text(catalogue()) if check is not None else None
    gid_t = torch.from_numpy(data["gid"])
    T = len(tc.templates)
    bar = tqdm(total=steps, desc="tinyvlm: train", disable=not progress)
    hist = []
    n_epochs = 0
    for ei, ep in enumerate(epochs):
        model.train()
        for idx in ep:
            x, g = to_tensors(data["crops"][idx], data["geom"][idx])
            x, g = augment(x, g, gen, tc)
            z = model(x, g)
            tpl = torch.randint(T, (len(idx),), generator=gen)
            loss_t = z.new_zeros(())
            for t in range(T):
                sel = (tpl == t).nonzero().flatten()
                if len(sel):
                    logits = (z[sel] @ banks[t].T) * scale.exp().clamp(max=100.0)
                    tgt = torch.from_numpy(targets[idx][sel.numpy(), t])
                    loss_t = loss_t + torch.nn.functional.cross_entropy(logits, tgt, reduction="sum")
            loss_t = loss_t / len(idx)
            loss_i = supcon(z, gid_t[idx], tc.instance_temperature)
            loss = loss_t + tc.instance_weight * loss_i
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            hist.append((float(loss_t.detach()), float(loss_i.detach())))
            bar.update(1)
            bar.set_postfix(text=f"{hist[-1][0]:.2f}", inst=f"{hist[-1][1]:.2f}")
        n_epochs = ei + 1
        if check is not None:
            model.eval()
            top1 = _top1(model, check, cat_emb)
            history.append(round(top1, 4))
            if top1 > best[0]:
                best = (top1, {k: v.detach().clone() for k, v in model.state_dict().items()}, n_epochs)
            elif n_epochs - best[2] >= int(tc.early_stop):
                break
    bar.close()
    if check is not None and best[1] is not None:
        model.load_state_dict(best[1])
    model.eval()
    info = {"steps": steps, "epochs_run": n_epochs, "best_epoch": best[2] if check is not None else n_epochs,
            "check_history": history,
            "caption_bank": n_texts, "logit_scale": float(scale.detach().exp()),
            "final_loss_text": float(np.mean([h[0] for h in hist[-20:]])) if hist else None,
            "final_loss_instance": float(np.mean([h[1] for h in hist[-20:]])) if hist else None}
    return model, info


def check_set(tc: TinyVLMTrainConfig) -> dict:
    """The small fixed check set: ``check_views`` views of train house ``check_seed`` (never trained on)."""
    from pipeline.world.splits import check_split

    check_split([tc.check_seed], "train")
    from dataclasses import replace

    return render_samples(int(tc.check_seed), replace(tc, mask_source="gt"), int(tc.check_views), 0)


def _top1(model: ImageTower, data: dict, cat_emb: np.ndarray) -> float:
    """Zero-shot category top-1 of ``data``'s samples over :func:`catalogue` (``cat_emb`` [60, 384])."""
    cats = catalogue()
    pred = (embed(model, data["crops"], data["geom"]) @ cat_emb.T).argmax(1)
    return float((pred == np.array([cats.index(f[0]) for f in data["fields"]])).mean())


def check_figures(model: ImageTower, tc: TinyVLMTrainConfig, text=None) -> dict:
    """Zero-shot category top-1 over :func:`catalogue` on the check set, and a feature checksum."""
    from pipeline.perception.text import MiniLMTextEncoder

    text = text or MiniLMTextEncoder()
    data = check_set(tc)
    z = embed(model, data["crops"], data["geom"])
    return {"check_seed": int(tc.check_seed), "check_masks": int(len(z)),
            "check_top1": round(_top1(model, data, text.encode_text(catalogue())), 4),
            "check_feature_sum": round(float(np.abs(z).sum()), 2)}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=DEFAULT_OUT, help="weights file (a JSON card is written beside it)")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("overrides", nargs="*", help="TinyVLMTrainConfig keys, e.g. epochs=4")
    a = ap.parse_args(argv)
    from omegaconf import OmegaConf

    from pipeline.config import resolve_path
    from pipeline.world.splits import SPLITS

    tc = load_config(a.overrides)
    torch.set_num_threads(int(tc.threads))
    seeds = SPLITS["train"].take(int(tc.n_houses))
    if tc.check_seed in seeds:
        raise SystemExit(f"check_seed {tc.check_seed} is one of the training houses; pick a later train seed")
    t0 = time.perf_counter()
    data = build_dataset(seeds, tc, int(tc.views_per_house), int(tc.goal_views_per_house), progress=not a.no_progress)
    t1 = time.perf_counter()
    model, info = train(data, tc, progress=not a.no_progress)
    t2 = time.perf_counter()
    out = resolve_path(a.out)
    meta = {"crop_size": int(tc.crop_size), "crop_margin": float(tc.crop_margin), "context": float(tc.context)}
    sha = save_tower(model, out, meta)
    from pipeline.perception.tinyvlm import load_tower

    card = {"weights": str(a.out), "sha256": sha, "bytes": out.stat().st_size,
            "train_seeds": [seeds[0], seeds[-1]], "n_houses": len(seeds), "n_samples": int(len(data["gid"])),
            "n_goal_view_samples": int(data["goal"].sum()), "n_instances": int(len(np.unique(data["gid"]))),
            "params": int(sum(p.numel() for p in model.parameters())),
            "seconds_render": round(t1 - t0, 1), "seconds_train": round(t2 - t1, 1), "threads": int(tc.threads),
            **info, **check_figures(load_tower(out)[0], tc),
            "config": OmegaConf.to_container(OmegaConf.structured(tc))}
    with open(out.with_suffix(".json"), "w") as fh:
        json.dump(card, fh, indent=2)
    print(json.dumps({k: v for k, v in card.items() if k != "config"}, indent=2))
    return card


if __name__ == "__main__":
    main()
