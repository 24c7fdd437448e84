"""Stage `score`: top-5 success per method and modality, what each method returns (mean predictions per goal,
share of goals with fewer than top-k), failure breakdown, report and figures."""

from __future__ import annotations

import numpy as np

from pipeline.baselines.vlmaps.io import fixed_list_to_numpy, trajectory_c2w
from pipeline.eval.config import validate_eval
from pipeline.eval.failures import failure_breakdown
from pipeline.eval.metrics import aggregate_scores, per_goal_scores
from pipeline.eval.plots import house_image, pick_goals, success_bars, topdown_predictions
from pipeline.eval.report import build_report
from pipeline.runner import StageContext, StageSpec

SPEC = StageSpec(name="score", version=3, inputs=("localize", "goals", "explore", "memory", "reconstruct"),
                 config=("eval",))


def preflight(cfg) -> None:
    """Before any stage runs: valid scoring values."""
    validate_eval(cfg.eval)


def _lagmemo_failures(ctx, per_goal, goals, lag, cfg):
    memory, recon, explore, loc = (ctx.inputs[n] for n in ("memory", "reconstruct", "explore", "localize"))
    misses = per_goal[(per_goal["method"] == lag) & ~per_goal["success"].astype(bool)]
    feats = memory.zarr("features")
    entry = np.asarray(feats["entry"][:]).astype(np.int64)
    means = np.asarray(recon.zarr("gaussians")["means"][:], dtype=np.float64)
    if len(entry) != len(means):
        return None, misses, (f"memory has {len(entry)} Gaussians but reconstruct has {len(means)}; "
                              "breakdown skipped")
    cb = memory.arrow("codebook")
    keep = np.asarray(cb.column("keep").to_numpy(zero_copy_only=False), bool) if "keep" in cb.column_names \
        else np.ones(cb.num_rows, bool)
    cb_entry = np.asarray(cb.column("entry").to_numpy())[keep]
    cb_feat = fixed_list_to_numpy(cb.column("feature"))[keep]
    emb_t = loc.arrow("goal_embeddings")
    emb = dict(zip(emb_t.column("goal_id").to_pylist(), fixed_list_to_numpy(emb_t.column("embedding"))))
    inst = explore.table("instances") if (explore.path / "instances.parquet").exists() else None
    f = failure_breakdown(misses, goals, inst, means, entry, cb_entry, cb_feat, emb, cfg.failure, int(cfg.top_k))
    return f, misses, ""


def run(ctx: StageContext) -> dict:
    cfg = ctx.cfg.eval
    loc, goals_art, explore = ctx.inputs["localize"], ctx.inputs["goals"], ctx.inputs["explore"]
    goals = goals_art.table("goals")
    pred = loc.table("predictions")
    methods = list(loc.attrs.get("methods", list(dict.fromkeys(pred["method"]))))
    per_goal = per_goal_scores(pred, goals, float(cfg.success_radius_m), int(cfg.top_k), methods)
    scores = aggregate_scores(per_goal, methods, int(cfg.top_k))
    ctx.out.write_table("scores", scores)
    ctx.out.write_table("per_goal", per_goal)

    lag = next((m for m in methods if m.startswith("lagmemo")), None)
    failures, note, n_missed = None, "No LagMemo method was localised.", 0
    if lag is not None:
        failures, misses, note = _lagmemo_failures(ctx, per_goal, goals, lag, cfg)
        n_missed = len(misses)
    if failures is not None:
        ctx.out.write_table("failures", failures)

    # figures
    m = explore.zarr("map")
    occ = m["occupied_sensed"] if "occupied_sensed" in m else m["occupied"]
    house = house_image(m["seen"][:] if "seen" in m else None, m["navigable"][:], occ[:])
    c2w = trajectory_c2w(explore)
    traj = c2w[np.isfinite(c2w).all(axis=(1, 2))][:, [0, 2], 3]
    pngs = ["topdown_predictions.png", "success_bars.png"]
    topdown_predictions(ctx.out.file(pngs[0]), house, m.attrs["origin_xz"], float(m.attrs["cell_m"]), traj,
                        pick_goals(goals, int(cfg.plot.goals_per_modality)), pred, dpi=int(cfg.plot.dpi),
                        rooms=m.attrs.get("rooms"))
    success_bars(ctx.out.file(pngs[1]), scores, dpi=int(cfg.plot.dpi))

    meta = {"top_k": int(cfg.top_k), "radius_m": float(cfg.success_radius_m),
            "n_goals": int(loc.attrs.get("n_goals", per_goal["goal_id"].nunique())),
            "n_skipped": int(loc.attrs.get("n_skipped", 0)), "lagmemo_method": lag, "n_missed": n_missed,
            "failure_note": note, "pngs": pngs,
            "upstream": {n: a.key for n, a in ctx.inputs.items()}}
    ctx.out.file("report.md").write_text(build_report(ctx.scene, scores, failures, meta))
    table = {f"{r.method}/{r.modality}": round(float(r.success), 4) for r in scores.itertuples()}
    ctx.out.attrs.update({"methods": methods, "success": table, "n_goals": meta["n_goals"],
                          "n_skipped": meta["n_skipped"], "n_missed_lagmemo": n_missed})
    if failures is not None:
        ctx.out.attrs["failure_counts"] = failures["reason"].value_counts().to_dict()
    return {"success": table}
