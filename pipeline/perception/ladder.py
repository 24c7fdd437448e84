"""The sensor ladder: the tinyvlm image tower grown one change per rung, every rung measured on dev houses.

    .venv/bin/python -m pipeline.perception.ladder [rungs=crop32,width32] [out=DIR] [publish=true]

(``make sensor-ladder``). The ladder, its dev houses and its selection rule are ``conf/perception/ladder.yaml``
(written before any rung ran). Rungs are cumulative: rung k trains the configuration kept so far plus its own
overrides; a rung that does not pay (the rule below) is dropped and the next one builds on the last kept one.

Per rung (ground truth labels the measurements only; the tower under test sees pixels and depth):

* the training itself (``train_tinyvlm``: train houses only), its seconds (rendering excluded: each train
  house's frames are rendered once and shared by every rung with the same render settings), parameters, bytes;
* the dev card (:func:`pipeline.perception.sensor_card.measure` on ground-truth masks of the dev houses):
  single-view zero-shot top-1 by catalogue name and by the goal's own word, per vocabulary split, and the
  image goal among observed instances of its category;
* the per-frame verifier AUC per modality on the frames of ``make calibrate-verify`` (the same dev houses,
  ``nav.calibrate`` settings and draws: positives show a target, negatives another object or its room),
  each frame scored as :meth:`pipeline.nav.verify.Verifier.check` scores it (the best eligible mask's cosine
  to the goal embedding; image goals by embedding); frames are rendered and segmented once for all rungs;
* inference cost: masks per second of the card's encoding and the ``perceive`` stage's seconds on the demo
  house (its upstream cached), with the load average around the rung.

Objective (each in percent): the mean of single-view top-1, synonym-split top-1 by the goal's word, the image
goal top-1 and 100 x the mean AUC over modalities. Rule (``rule`` in the YAML): a rung is kept when its objective
is at least ``min_gain`` points above the last kept rung's and its training and ``perceive`` times are within
``budget``; the chosen configuration is the last kept rung. Results: ``<out>/sensor_ladder.{json,md}`` and one
JSON per rung under ``<out>/sensor_ladder/`` (a rerun reuses a rung whose recorded configuration is the one it
would train, so an interrupted ladder resumes), weights under the artifact root's ``sensor_ladder/``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from pipeline.errors import UserError

YAML = "conf/perception/ladder.yaml"
CLI_OPTS = ("rungs", "new", "out", "publish")
USAGE = """usage: python -m pipeline.perception.ladder [rungs=NAME,NAME] [new=N] [out=DIR] [publish=true]   (make sensor-ladder)

Grows the tinyvlm image tower one change per rung (conf/perception/ladder.yaml) and measures every rung on
dev houses: card top-1 by name and by the goal's word, image-goal match, per-frame verifier AUC, training and
inference time. Writes sensor_ladder.{json,md} and one JSON per rung (a rerun resumes).
  rungs=A,B        run only these rungs (names from the YAML)
  new=N            train at most N rungs without a recorded result this time (the rest stay pending; 0 = all)
"""


def load_ladder() -> dict:
    from omegaconf import OmegaConf

    from pipeline.config import resolve_path
    from pipeline.world.splits import check_split

    lad = OmegaConf.to_container(OmegaConf.load(resolve_path(YAML)), resolve=True)
    try:
        check_split([int(h) for h in lad["houses"]], "dev")
    except ValueError as e:
        raise UserError(f"sensor ladder: {e}; the ladder measures on dev houses only ({YAML})") from None
    names = [r["name"] for r in lad["rungs"]]
    if len(set(names)) != len(names):
        raise UserError(f"sensor ladder: rung names repeat in {YAML}")
    return lad


def objective(res: dict) -> float:
    """The rule's objective of one rung's measurements (module doc), in percent."""
    c = res["card"]
    parts = [c["top1"], c["synonym_top1_query_words"], c["image_goal_top1"],
             100.0 * float(np.mean([res["auc"][m] for m in ("object", "text", "image")]))]
    return float(np.mean(parts))


def within_budget(res: dict, budget: dict) -> bool:
    return (res["seconds_train"] <= float(budget["train_s"]) and
            (res.get("perceive_s") is None or res["perceive_s"] <= float(budget["perceive_s"])))


def decide(results: list[dict], min_gain: float, budget: dict) -> list[bool]:
    """Which rungs are kept, in ladder order: the first (base) always; later ones by the rule (module doc)."""
    kept, best = [], None
    for r in results:
        ok = best is None or (objective(r) >= best + float(min_gain) and within_budget(r, budget))
        kept.append(bool(ok))
        if ok:
            best = objective(r)
    return kept


# -- the verifier's frames ------------------------------------------------------------------------------

class VerifierFrames:
    """The per-frame calibration frames of the dev houses (``pipeline.nav.calibrate.goal_frames``), rendered
    and segmented once; :meth:`auc` scores them with one encoder."""

    def __init__(self, scene: str, houses: list[int], overrides: list[str], progress: bool = True):
        from tqdm import tqdm

        from pipeline import runner
        from pipeline.nav.calibrate import FrameBank, goal_frames
        from pipeline.nav.run import build_sim
        from pipeline.perception import build_segmenter

        self.houses = []
        for h in houses:
            cfg = runner.compose([f"scene={scene}", f"scene.seed={h}", *overrides, "runtime.progress=false"])
            arts = runner.run_target(cfg, "goals", report=lambda s: None)
            goals = arts["goals"].table("goals")
            if "scorable" in goals:
                goals = goals[goals["scorable"].astype(bool)]
            gimg = arts["goals"].zarr("goal_images") if (arts["goals"].path / "goal_images.zarr").exists() else None
            sim = build_sim(cfg.scene, cfg.explore)
            seg = build_segmenter(cfg.perception, intrinsics=sim.intrinsics)
            bank = FrameBank(sim, cfg.nav.calibrate)
            frames, rows = {}, []
            for _, goal in tqdm(goals.iterrows(), total=len(goals), desc=f"ladder frames {h}", disable=not progress):
                pos, neg = goal_frames(bank, goal, cfg.nav.calibrate)
                for obs, label in [(o, True) for o, _ in pos] + [(o, False) for o, _, _ in neg]:
                    if id(obs) not in frames:
                        frames[id(obs)] = (obs.rgb, obs.depth, seg.segment_with_scores(obs.rgb, obs.depth)[0])
                    rows.append((str(goal["goal_id"]), str(goal["modality"]), bool(label), id(obs)))
            self.houses.append({"cfg": cfg, "goals": goals, "gimg": gimg, "frames": frames, "rows": rows})

    def auc(self, encoder) -> dict:
        """{modality: ROC AUC of the verifier's per-frame score} with ``encoder``; plus the counts."""
        from omegaconf import OmegaConf

        from pipeline.eval.localize import encode_goals
        from pipeline.nav.calibrate import roc_auc
        from pipeline.nav.verify import GoalQuery, Verifier

        scores = {m: ([], []) for m in ("object", "text", "image")}
        for hs in self.houses:
            cfg = hs["cfg"]
            enc = encode_goals(hs["goals"], hs["gimg"], encoder, str(cfg.localize.object_template))
            emb = dict(zip(enc.goal_ids, enc.embedding))
            frames = hs["frames"]

            class Replay:               # the frame's masks, segmented once (the segmenter does not change)
                def segment_with_scores(self, rgb, depth, instance=None):
                    return frames[self.key][2], None

            rep = Replay()
            vcfg = OmegaConf.create({**OmegaConf.to_container(cfg.nav.verify, resolve=True), "image_mode": "embedding"})
            ver = Verifier(rep, encoder, vcfg)
            for gid, mod, label, key in hs["rows"]:
                if gid not in emb:
                    continue
                rep.key = key
                rgb, depth, _ = frames[key]
                s = ver.check(rgb, depth, GoalQuery(gid, mod, emb[gid], None)).score
                scores[mod][0 if label else 1].append(s)
        return {m: float(roc_auc(p, n)) for m, (p, n) in scores.items()} | {
            "n": {m: [len(p), len(n)] for m, (p, n) in scores.items()}}


# -- one rung -------------------------------------------------------------------------------------------

def perceive_seconds(weights: Path, sha: str) -> float:
    """Seconds of the demo house's ``perceive`` stage with these weights (its upstream run or reused first)."""
    from pipeline import runner

    cfg = runner.compose(["scene=demo", f"perception.tinyvlm.weights={weights}",
                          f"perception.tinyvlm.weights_sha256={sha}", "runtime.progress=false"])
    runner.run_target(cfg, "explore", report=lambda s: None)
    t0 = time.perf_counter()
    runner.run_target(cfg, "perceive", report=lambda s: None)
    return round(time.perf_counter() - t0, 1)


def run_rung(name: str, tc, lad: dict, frames: VerifierFrames, rendered: dict, weights_dir: Path,
             progress: bool = True) -> dict:
    import torch

    from pipeline.perception.tinyvlm import load_tower, save_tower
    from pipeline.perception.train_tinyvlm import build_dataset, check_figures
    from pipeline.perception.train_tinyvlm import train as train_tower
    from pipeline.world.splits import SPLITS

    load0 = os.getloadavg()
    torch.set_num_threads(int(tc.threads))
    seeds = SPLITS["train"].take(int(tc.n_houses))
    t0 = time.perf_counter()
    data = build_dataset(seeds, tc, int(tc.views_per_house), int(tc.goal_views_per_house), progress=progress,
                         rendered=rendered)
    t1 = time.perf_counter()
    model, info = train_tower(data, tc, progress=progress)
    t2 = time.perf_counter()
    weights_dir.mkdir(parents=True, exist_ok=True)
    path = weights_dir / f"{name}.pt"
    sha = save_tower(model, path, {"crop_size": int(tc.crop_size), "crop_margin": float(tc.crop_margin),
                                   "context": float(tc.context)})
    res = measure_weights(path, sha, lad, frames, progress)
    return {"name": name, "config": asdict(tc), "params": int(sum(p.numel() for p in model.parameters())),
            "n_samples": int(len(data["gid"])), "seconds_data": round(t1 - t0, 1), "seconds_train": round(t2 - t1, 1),
            **info, **check_figures(load_tower(path)[0], tc), **res, "load_before": [round(x, 2) for x in load0],
            "load_after": [round(x, 2) for x in os.getloadavg()]}


def measure_weights(path: Path, sha: str, lad: dict, frames: VerifierFrames, progress: bool = True) -> dict:
    """The dev card, the verifier AUC and the inference costs of one weights file (module doc)."""
    from pipeline.perception.config import TinyVLMConfig
    from pipeline.perception.sensor_card import measure
    from pipeline.perception.tinyvlm import TinyVLMEncoder

    over = [f"perception.tinyvlm.weights={path}", f"perception.tinyvlm.weights_sha256={sha}"]
    card = measure([int(h) for h in lad["houses"]], "dev", ["tinyvlm"], int(lad["card_stride"]), 20,
                   [*over, *lad.get("overrides", [])], str(lad["scene"]), progress=progress)["encoders"]["tinyvlm"]
    enc = TinyVLMEncoder(TinyVLMConfig(weights=str(path), weights_sha256=sha))
    split = card["zero_shot_by_split"]
    return {"weights": str(path), "sha256": sha, "bytes": Path(path).stat().st_size,
            "card": {"top1": 100 * card["zero_shot_top1"], "top5": 100 * card["zero_shot_top5"],
                     **{f"{sp}_top1": 100 * split[sp]["top1"] for sp in split if split[sp]["top1"] is not None},
                     **{f"{sp}_top1_query_words": 100 * split[sp]["top1_query_words"] for sp in split
                        if split[sp]["top1_query_words"] is not None},
                     "n_masks": card["n_object_masks"], "image_goal_top1": 100 * card["image_goal_top1"],
                     "image_goal_chance": 100 * card["image_goal_chance"], "image_goal_n": card["image_goal_n"],
                     "within_category_retrieval_top1": 100 * card["within_category_retrieval_top1"],
                     "masks_per_s": card["masks_per_s"]},
            "ms_per_mask": round(1000.0 / max(card["masks_per_s"], 1e-9), 3), "auc": frames.auc(enc),
            "perceive_s": perceive_seconds(path, sha) if lad.get("perceive", True) else None}


# -- report ---------------------------------------------------------------------------------------------

def _short(override: str) -> str:
    """An override as the table shows it: a list value by its length ("templates: 9 entries")."""
    key, _, value = override.partition("=")
    if value.startswith("["):
        return f"{key}: {len(json.loads(value))} entries"
    return override


def markdown(res: dict) -> str:
    f1 = (lambda x: "-" if x is None else f"{x:.1f}")
    lines = [f"Dev houses {res['houses']} ({res['scene']}); rule: {res['rule']['text']}", "",
             "| rung | change | kept | top-1 | seen | synonym (word) | unseen (word) | image goal (chance) | "
             "AUC obj / text / img | objective | train s | ms/mask | perceive s | params | load |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    rows = ([(res["reference"], None)] if res.get("reference") else []) + list(zip(res["rungs"], res["kept"]))
    for r, k in rows:
        c, a = r["card"], r["auc"]
        change = "(shipped weights)" if k is None else (" ".join(map(_short, r["overrides"])) or "(base)")
        lines.append(
            f"| {r['name']} | {change} | {'-' if k is None else 'yes' if k else 'no'} | {f1(c['top1'])} | "
            f"{f1(c.get('seen_top1'))} | {f1(c.get('synonym_top1_query_words'))} | {f1(c.get('unseen_top1_query_words'))} | "
            f"{f1(c['image_goal_top1'])} ({f1(c['image_goal_chance'])}) | "
            f"{a['object']:.3f} / {a['text']:.3f} / {a['image']:.3f} | {objective(r):.1f} | {f1(r.get('seconds_train'))} | "
            f"{r['ms_per_mask']:.3f} | {f1(r['perceive_s'])} | {r.get('params', '-')} | {r['load_before'][0]:.1f} |")
    if res.get("chosen"):
        lines += ["", f"Chosen: `{res['chosen']}` (the last kept rung): {' '.join(res['chosen_overrides'] or []) or 'the base'}."]
    if res.get("pending"):
        lines += ["", "Not run yet (the ladder resumes from here): " + ", ".join(f"`{n}`" for n in res["pending"]) + "."]
    for n in res.get("not_run", []):
        lines += ["", f"Not built: {n}."]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    from pipeline.config import resolve_path
    from pipeline.eval.results import machine
    from pipeline.perception.train_tinyvlm import load_config

    from pipeline.studies import OUT_USAGE, answer_help, split_opts, study_out

    if answer_help(argv, USAGE + OUT_USAGE):
        return 0
    try:
        opts, bad = split_opts(argv, CLI_OPTS)
        if bad:
            raise UserError(f"sensor ladder: unknown option {bad[0]!r} (options: {', '.join(CLI_OPTS)})")
        lad = load_ladder()
        from pipeline import runner

        root = resolve_path(str(runner.compose([]).paths.artifacts))
        out = study_out(opts, root).path
        only = set(opts["rungs"].split(",")) if "rungs" in opts else None
        try:
            budget_new = int(opts.get("new", 0))
        except ValueError:
            raise UserError(f"sensor ladder: new={opts['new']!r} is not a whole number") from None
        names = [r["name"] for r in lad["rungs"]]
        if only and not only <= set(names):
            raise UserError(f"sensor ladder: unknown rung {sorted(only - set(names))[0]!r} (rungs: {', '.join(names)})")
        base = load_config(list(lad.get("base", [])))
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    (out / "sensor_ladder").mkdir(parents=True, exist_ok=True)
    frames = VerifierFrames(str(lad["scene"]), [int(h) for h in lad["houses"]], list(lad.get("overrides", [])))
    rendered: dict = {}
    reference = None
    if lad.get("reference"):
        from pipeline.perception.config import TinyVLMConfig

        ref = TinyVLMConfig()
        rpath = out / "sensor_ladder" / "reference.json"
        reference = json.loads(rpath.read_text()) if rpath.exists() else None
        if reference is None or reference.get("sha256") != ref.weights_sha256:
            reference = {"name": "shipped weights (not retrained)", "load_before": [round(x, 2) for x in os.getloadavg()],
                         **measure_weights(resolve_path(ref.weights), ref.weights_sha256, lad, frames)}
            rpath.write_text(json.dumps(reference, indent=1))
    results, kept_over, skipped, trained = [], [], [], 0
    for rung in lad["rungs"]:
        name = rung["name"]
        if only is not None and name not in only:
            continue
        if rung.get("requires") and not any(r["name"] == rung["requires"] and k for r, k in
                                            zip(results, decide(results, lad["rule"]["min_gain"], lad["rule"]["budget"]))):
            skipped.append(name)                # its premise was dropped: not tried
            continue
        over = kept_over + list(rung.get("overrides", []))
        tc = load_config([*lad.get("base", []), *over])
        path = out / "sensor_ladder" / f"{name}.json"
        res = None
        if path.exists():
            old = json.loads(path.read_text())
            if old.get("config") == json.loads(json.dumps(asdict(tc))):
                res = old
        if res is None:
            if budget_new > 0 and trained >= budget_new:
                break                               # the rest stays pending (a rerun resumes here)
            trained += 1
            print(f"sensor ladder: rung {name}: {' '.join(over) or '(base)'}", flush=True)
            res = run_rung(name, tc, lad, frames, rendered, root / "sensor_ladder")
            res["overrides"] = list(rung.get("overrides", []))
            res["cumulative"] = over
            tmp = path.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(res, indent=1))
            os.replace(tmp, path)
        results.append(res)
        keep = decide(results, lad["rule"]["min_gain"], lad["rule"]["budget"])[-1]
        if keep and len(results) > 1:
            kept_over = over
        print(f"sensor ladder: {name}: objective {objective(res):.1f}, {'kept' if keep else 'dropped'}", flush=True)
    kept = decide(results, lad["rule"]["min_gain"], lad["rule"]["budget"])
    chosen = [r["name"] for r, k in zip(results, kept) if k][-1] if results else None
    summary = {"scene": lad["scene"], "houses": lad["houses"], "rule": lad["rule"], "base": asdict(base),
               "reference": reference,
               "rungs": results, "kept": kept, "chosen": chosen,
               "chosen_overrides": next((r["cumulative"] for r in results if r["name"] == chosen), None),
               "not_run": lad.get("not_run", []),
               "skipped": skipped,
               "pending": [r["name"] for r in lad["rungs"] if r["name"] not in {x["name"] for x in results} | set(skipped)],
               "machine": machine()}
    tmp = out / "sensor_ladder.json.tmp"
    tmp.write_text(json.dumps(summary, indent=1))
    os.replace(tmp, out / "sensor_ladder.json")
    (out / "sensor_ladder.md").write_text(markdown(summary) + "\n")
    print(markdown(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
