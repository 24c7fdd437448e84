"""Effect of encoding goals only from what a user gives, on cached artifacts.

``python -m benchmarks.bench_query_inputs [scene=demo] [out=DIR] [overrides ...]`` opens the scene's latest
memory, vlmaps, goals and explore artifacts (run ``make localize`` first), and queries both methods
twice with the same perception encoder: with the *legacy* goal encoding (object goals by their
catalogue category, image goals with the goal view's rendered depth: what localize did before
it encoded goals from the user's input only) and with the current one (:func:`pipeline.eval.localize.encode_goals`: object goals by
their query words, image goals from RGB alone). Scores both per modality and per open-vocabulary
split (seen / synonym / unseen) and writes ``query_inputs_<scene>.{md,json}`` into the unpublished
benchmark results (:func:`pipeline.studies.bench_results`; ``out=benchmarks/results`` publishes).
No stage is recomputed; nothing here is used by the pipeline.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
import pandas as pd

from pipeline.eval.localize import EncodedGoals, encode_goals, lagmemo_method_name, query_methods
from pipeline.eval.metrics import per_goal_scores


def legacy_encode(goals: pd.DataFrame, gimg, encoder, template: str = "{}") -> EncodedGoals:
    """The pre-#22 encoding: object goals by ``category``, image goals with the goal view's depth."""
    g = goals[goals["scorable"].astype(bool)]
    ids, mods, embs = [], [], []
    for _, goal in g.iterrows():
        if goal["modality"] == "object":
            e = encoder.encode_text([template.format(goal["category"])])[0]
        elif goal["modality"] == "text":
            e = encoder.encode_text([str(goal["query"])])[0]
        else:
            i = int(goal["image_index"])
            e = encoder.encode_image(np.asarray(gimg["rgb"][i]), instance=None,
                                     depth=np.asarray(gimg["depth"][i], np.float32))
            if hasattr(encoder, "model") and hasattr(encoder, "size"):      # tinyvlm ignores depth now: redo it
                from pipeline.perception.tinyvlm import embed, prepare_image

                crops, geom = prepare_image(np.asarray(gimg["rgb"][i], np.uint8),
                                            np.asarray(gimg["depth"][i], np.float32), encoder.size)
                e = embed(encoder.model, crops, geom)[0]
        e = np.asarray(e, np.float32).reshape(-1)
        embs.append(e / max(np.linalg.norm(e), 1e-12))
        ids.append(goal["goal_id"])
        mods.append(goal["modality"])
    return EncodedGoals(ids, mods, np.stack(embs), np.zeros(len(ids)), int((~goals["scorable"].astype(bool)).sum()))


def table(per_goal: pd.DataFrame, goals: pd.DataFrame) -> pd.DataFrame:
    pg = per_goal.merge(goals[["goal_id", "split"]], on="goal_id")
    rows = []
    for m, pm in pg.groupby("method"):
        for key, col in [("object", "modality"), ("text", "modality"), ("image", "modality"),
                         ("seen", "split"), ("synonym", "split"), ("unseen", "split")]:
            s = pm[pm[col] == key]
            rows.append({"method": m, "group": key, "n": len(s), "success": float(s["success"].mean()) if len(s) else np.nan})
        rows.append({"method": m, "group": "average", "n": len(pm), "success": float(pm["success"].mean())})
    return pd.DataFrame(rows)


def main(argv: list[str]) -> int:
    from pipeline.baselines.vlmaps import VLMapIndex
    from pipeline.baselines.vlmaps.query import query_config_from_attrs
    from pipeline.config import resolve_path
    from pipeline.memory.query import MemoryIndex
    from pipeline.perception import build_encoder
    from pipeline.runner import compose, run_target

    from pipeline.studies import bench_results, split_opts

    opts, argv = split_opts(argv, ("out",))
    scene = next((a.split("=", 1)[1] for a in argv if a.startswith("scene=")), "demo")
    cfg = compose([f"scene={scene}", *[a for a in argv if not a.startswith("scene=")]])
    t0 = time.perf_counter()
    arts = run_target(cfg, "localize")        # cached after `make localize`
    memory, vlmaps, goals_art = arts["memory"], arts["vlmaps"], arts["goals"]
    encoder = build_encoder(cfg.perception)
    qcfg = query_config_from_attrs(vlmaps.attrs)
    vocab = encoder.encode_text(list(qcfg.vocabulary)) if qcfg.mode != "threshold" and qcfg.vocabulary else None
    indexes = {lagmemo_method_name(memory.attrs): MemoryIndex.from_artifact(memory),
               "vlmaps": VLMapIndex.from_artifact(vlmaps, qcfg, vocab)}
    goals = goals_art.table("goals")
    gimg = goals_art.zarr("goal_images")
    radius, k = float(cfg.eval.success_radius_m), int(cfg.eval.top_k)
    out = {}
    for name, enc in (("legacy (category, goal depth)", legacy_encode(goals, gimg, encoder, str(cfg.localize.object_template))),
                      ("current (query words, RGB only)", encode_goals(goals, gimg, encoder, str(cfg.localize.object_template)))):
        pred, _ = query_methods(indexes, enc, k)
        out[name] = table(per_goal_scores(pred, goals, radius, k), goals)
    lines = [f"## Goal encoding: legacy / from the user's input only (scene `{scene}`, goals `{goals_art.key}`, "
             f"memory `{memory.key}`)", "",
             "Top-5 success (%) with the same memory, grid and encoder; only the goal encoding differs.", "",
             "| encoding | method | object | text | image | seen | synonym | unseen | average |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, t in out.items():
        for m, tm in t.groupby("method"):
            c = tm.set_index("group")
            cell = lambda g: f"{100 * c.loc[g, 'success']:.1f} ({int(c.loc[g, 'n'])})" if c.loc[g, "n"] else "-"
            lines.append(f"| {name} | {m} | " + " | ".join(cell(g) for g in ("object", "text", "image", "seen",
                                                                             "synonym", "unseen", "average")) + " |")
    md = "\n".join(lines) + "\n"
    res = bench_results(resolve_path(opts["out"]) if "out" in opts else None)
    res.mkdir(parents=True, exist_ok=True)
    (res / f"query_inputs_{scene}.md").write_text(md)
    (res / f"query_inputs_{scene}.json").write_text(json.dumps(
        {"scene": scene, "goals": goals_art.key, "memory": memory.key, "seconds": round(time.perf_counter() - t0, 1),
         **{n: t.to_dict(orient="records") for n, t in out.items()}}, indent=1))
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
