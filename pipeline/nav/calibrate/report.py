"""The markdown report of the verifier calibration (``verify_calibration.md``)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline.nav.calibrate.stats import NEG_PASS_RATES, SCAN_INSTANCE_GROUPS, SCAN_RULES


def house_counts(df: pd.DataFrame) -> dict:
    """{modality: {goals, goals_without_view, pos, neg_other, neg_room}} of one house's table."""
    out = {}
    for m in ("object", "text", "image"):
        d = df[df["modality"] == m]
        none = d[d["kind"] == "none"]
        out[m] = {"goals": int(d["goal_id"].nunique()), "goals_without_view": int(none["goal_id"].nunique()),
                  "pos": int((d["kind"] == "target").sum()), "neg_other": int((d["kind"] == "other").sum()),
                  "neg_room": int((d["kind"] == "room").sum())}
    return out


def _fmt(x, nd=3) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    return f"{x:.{nd}f}" if isinstance(x, float) else str(x)


def summary_markdown(res: dict) -> str:
    s, ch = res["study"]["scores"], res["study"]["chosen"]
    kp = res["orb_keypoints"]
    c = res["calibrate"]
    lines = ["## Verifier calibration on dev houses (`make calibrate-verify`)", "",
             f"Scene {res['scene']}, dev houses {res['houses']}, frames {res['resolution']} (the exploration's "
             f"sensor). Per goal: up to {c['pos_frames']} views of a target from navigable cells "
             f"{c['dist_min_m']}-{c['dist_max_m']} m from its centre, facing it (positives); one such view of each "
             f"of the {c['neg_instances']} nearest other-category instances and {c['room_frames']} frame(s) of the "
             "target's room without a target pixel (negatives). Scores: `Verifier.check` of `pipeline/nav/verify.py` "
             "with localize's goal embedding. Ground truth only places the camera and labels frames. "
             f"Run on {res['machine']}; {res['seconds']} s.", "",
             "| modality / score | pos | neg | AUC | threshold | bal. acc. | TPR | FPR | median pos / neg | "
             "TPR / FPR at the thresholds configured when run |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, r in s.items():
        nd = 0 if name.endswith("orb") else 3
        lines.append(f"| {name} | {r['n_pos']} | {r['n_neg']} | {_fmt(r['auc'])} | {_fmt(r['threshold'], nd if nd else 0)} | "
                     f"{_fmt(r['balanced_accuracy'])} | {_fmt(r['tpr'])} | {_fmt(r['fpr'])} | "
                     f"{_fmt(r['pos_median'], nd or 1)} / {_fmt(r['neg_median'], nd or 1)} | "
                     f"{_fmt(r['current_tpr'], 2)} / {_fmt(r['current_fpr'], 2)} (at {_fmt(r['current_threshold'], 0 if nd == 0 else 2)}) |")
    sc = res["study"].get("scans")
    if sc:
        lines += ["", "### Scan level (the decision the agent makes)", "",
                  f"Per goal: up to {c['scan_pos']} scans from target views (positives) and {c['scan_neg']} from views of "
                  f"the nearest other-category instances farther than {res['indexing_m']} m (nav.indexing_m) from every "
                  f"target, whose frames show no target (negatives); a scan is {res['scan_turns']} left turns from the "
                  "heading that faces the viewed instance, so the frame facing it comes last, as when the agent arrives "
                  "at a candidate. A positive scan counts when it is accepted and the frame the rule takes has its "
                  "matched pixels on a target (half of them or more); a negative one counts as a false positive when "
                  "any frame passes. Rules: `first` = the first passing frame (the scan stops there), `best` = the "
                  "best-scoring frame of the whole scan. Threshold: the one maximising scan balanced accuracy.", "",
                  "| group | rule | pos / neg scans | AUC (scan max) | threshold | bal. acc. | TPR | FPR | "
                  "TPR / FPR at the thresholds configured when run |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
        for name in [k for k in sc if k != "current_rule"]:
            g = sc[name]
            for rule in SCAN_RULES:
                r = g[rule]
                nd = 0 if name.endswith("orb") else 4
                lines.append(f"| {name} | {rule} | {g['n_pos']} / {g['n_neg']} | {_fmt(g['auc_max'])} | "
                             f"{_fmt(r['threshold'], nd)} | {_fmt(r['balanced_accuracy'])} | {_fmt(r['tpr'])} | "
                             f"{_fmt(r['fpr'])} | {_fmt(r['current_tpr'], 2)} / {_fmt(r['current_fpr'], 2)} "
                             f"(at {_fmt(r['current_threshold'], nd)}) |")
        neg = [f"{name} {' / '.join(_fmt(t, 4) for t in sc[name]['neg_pass_thresholds'].values())}"
               for name in ("object+text/sensor", "image/embedding") if sc.get(name, {}).get("neg_pass_thresholds")]
        if neg:
            lines += ["", "Thresholds at which a scan at a wrong candidate passes with probability "
                      f"{' / '.join(str(p) for p in NEG_PASS_RATES)} (quantiles of the negative scans' best frame): "
                      + "; ".join(neg) + "."]
        if any(k in sc for k in SCAN_INSTANCE_GROUPS):
            lines += ["", "Rows named *instance masks* score the same sensor over the simulator's instance masks "
                      "(ground truth: what a perfect segmenter would hand the sensor), on the same frames; they bound "
                      "what better masks could give and are never used for a choice."]
        lines += ["", f"Scan-level optimum: scan_decision = **{ch['scan_decision']}** (higher mean scan balanced "
                  f"accuracy over object + text and image/{ch['image_mode']}), text_threshold = {ch['text_threshold']}, "
                  f"image_mode = **{ch['image_mode']}** (per-frame AUC), image_threshold = {ch['image_threshold']}, "
                  f"orb_min_inliers = {ch['orb_min_inliers']}. The thresholds the agent uses are chosen by the "
                  "dev-house navigation study `make tune-nav` (conf/tune/nav/verify.yaml), which compares settings "
                  "taken from this table."]
    fr = res["study"].get("chosen_per_frame") or ch
    lines += ["", f"{'Per-frame optimum' if sc else 'Chosen (conf/nav/default.yaml `verify:`)'}: "
              f"text_threshold = {fr['text_threshold']} (object + text pooled: the verifier has one threshold for both), "
              f"image_mode = **{ch['image_mode']}** (higher AUC), image_threshold = {fr['image_threshold']}, "
              f"orb_min_inliers = {fr['orb_min_inliers']}.", "",
              f"ORB keypoints at {res['resolution']} (upscaled {res['orb_upscale']}x): frames median "
              f"{_fmt(kp['frames']['median'], 0)} (10-90 %: {_fmt(kp['frames']['p10'], 0)}-{_fmt(kp['frames']['p90'], 0)}, "
              f"n = {kp['frames']['n']}; ORB stops at nav.verify.orb_features = {res['orb_features']}), goal pictures median {_fmt(kp['pictures']['median'], 0)} "
              f"({_fmt(kp['pictures']['p10'], 0)}-{_fmt(kp['pictures']['p90'], 0)}, n = {kp['pictures']['n']}).", "",
              "The same verifier (and so this one calibration) serves every navigation method (lagmemo, vlmaps, "
              "frontier, oracle_candidates): the same budget for all.", "",
              "| house | modality | goals | without a view | pos | neg (other) | neg (room) |",
              "|---|---|---:|---:|---:|---:|---:|"]
    for h, per in res["per_house"].items():
        for m, v in per.items():
            lines.append(f"| {h} | {m} | {v['goals']} | {v['goals_without_view']} | {v['pos']} | {v['neg_other']} | "
                         f"{v['neg_room']} |")
    return "\n".join(lines) + "\n"
