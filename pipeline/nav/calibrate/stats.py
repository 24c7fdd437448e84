"""Statistics of the verifier calibration: ROC AUC, the balanced-accuracy threshold per frame and per scan,
and the study's choice of thresholds, scan rule and image mode (module doc of :mod:`pipeline.nav.calibrate`)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from pipeline.nav.config import SCAN_DECISIONS as SCAN_RULES

THRESHOLD_DECIMALS = 4    # thresholds written to the config are rounded down to this many decimals


def roc_auc(pos, neg) -> float:
    """Area under the ROC curve = P(positive score > negative score) + 0.5 P(equal) (Mann-Whitney U over
    mid-ranks of the pooled scores). NaN when either side is empty."""
    pos, neg = np.asarray(pos, np.float64).ravel(), np.asarray(neg, np.float64).ravel()
    p, n = len(pos), len(neg)
    if p == 0 or n == 0:
        return float("nan")
    allv = np.concatenate([pos, neg])
    u, inv, counts = np.unique(allv, return_inverse=True, return_counts=True)
    upper = np.cumsum(counts)                       # 1-based rank of the last member of each tie group
    mid = upper - (counts - 1) / 2.0                # mid-rank of each tie group
    r_pos = mid[inv[:p]].sum()
    return float((r_pos - p * (p + 1) / 2.0) / (p * n))


def rates(pos, neg, t: float) -> tuple[float, float]:
    """(TPR, FPR) of the rule "accept when score >= t"."""
    pos, neg = np.asarray(pos, np.float64), np.asarray(neg, np.float64)
    tpr = float((pos >= t).mean()) if len(pos) else float("nan")
    fpr = float((neg >= t).mean()) if len(neg) else float("nan")
    return tpr, fpr


def best_threshold(pos, neg) -> tuple[float, float, float, float]:
    """(threshold, balanced accuracy, TPR, FPR) of the rule "accept when score >= t" that maximises the
    balanced accuracy (TPR + 1 - FPR) / 2 over the observed scores as thresholds; ties go to the lowest."""
    pos, neg = np.asarray(pos, np.float64).ravel(), np.asarray(neg, np.float64).ravel()
    if len(pos) == 0 or len(neg) == 0:
        return float("nan"), float("nan"), float("nan"), float("nan")
    cand = np.unique(np.concatenate([pos, neg]))                 # ascending
    ps, ns = np.sort(pos), np.sort(neg)
    tpr = 1.0 - np.searchsorted(ps, cand, side="left") / len(ps)   # share of positives >= t
    fpr = 1.0 - np.searchsorted(ns, cand, side="left") / len(ns)
    bal = (tpr + 1.0 - fpr) / 2.0
    i = int(np.argmax(bal))                                       # first maximum = lowest threshold
    return float(cand[i]), float(bal[i]), float(tpr[i]), float(fpr[i])


def floor_to(x: float, decimals: int) -> float:
    """``x`` rounded down to ``decimals`` decimals (a threshold never rises above the chosen score)."""
    f = 10.0 ** decimals
    return math.floor(x * f + 1e-9) / f


def quantiles(v) -> dict:
    v = np.asarray(v, np.float64)
    if len(v) == 0:
        return {"n": 0, "median": None, "p10": None, "p90": None}
    return {"n": int(len(v)), "median": float(np.median(v)), "p10": float(np.percentile(v, 10)),
            "p90": float(np.percentile(v, 90))}


def summarize(df: pd.DataFrame, score: str, decimals: int | None) -> dict:
    """Study figures of one score column over rows of ``df`` with a ``positive`` label."""
    d = df[np.isfinite(df[score].to_numpy(np.float64))]
    pos, neg = d.loc[d["positive"], score].to_numpy(), d.loc[~d["positive"], score].to_numpy()
    t, bal, tpr, fpr = best_threshold(pos, neg)
    if decimals is not None and np.isfinite(t):
        t = floor_to(t, decimals)
        tpr, fpr = rates(pos, neg, t)
        bal = (tpr + 1.0 - fpr) / 2.0
    return {"n_pos": int(len(pos)), "n_neg": int(len(neg)), "auc": roc_auc(pos, neg), "threshold": t,
            "balanced_accuracy": bal, "tpr": tpr, "fpr": fpr,
            "pos_median": float(np.median(pos)) if len(pos) else None,
            "neg_median": float(np.median(neg)) if len(neg) else None}


# -- scan-level statistics ------------------------------------------------------------------------------

def scan_matrix(rows: pd.DataFrame, score: str, on_target: str, turns: int) -> tuple[np.ndarray, np.ndarray]:
    """([S, F] scores in scan order, [S, F] bool "the frame's matched pixels lie on a target") of the scan
    rows (one per frame, columns ``scan``, ``frame`` 1..F); non-finite scores become -inf."""
    if len(rows) == 0:
        return np.zeros((0, turns)), np.zeros((0, turns), bool)
    r = rows.sort_values(["scan", "frame"])
    n = r["scan"].nunique()
    sc = r[score].to_numpy(np.float64).reshape(n, turns)
    sc = np.where(np.isfinite(sc), sc, -np.inf)
    return sc, r[on_target].to_numpy(bool).reshape(n, turns)


def scan_rates(s_pos: np.ndarray, t_pos: np.ndarray, s_neg: np.ndarray, thresholds, rule: str):
    """(TPR [T], FPR [T]) of scans under "accept when a frame scores >= t". A positive scan ([P, F] scores,
    [P, F] on-target flags, frames in scan order) counts when it is accepted *and* the frame the rule takes
    lies on a target (``first``: the first passing frame; ``best``: the best-scoring frame); a negative scan
    ([N, F]) counts as a false positive when any frame passes (both rules)."""
    t = np.asarray(thresholds, np.float64).reshape(-1)                      # [T]
    if len(s_neg):
        fpr = (s_neg.max(axis=1)[None, :] >= t[:, None]).mean(axis=1)
    else:
        fpr = np.full(len(t), np.nan)
    if len(s_pos) == 0:
        return np.full(len(t), np.nan), fpr
    if rule == "best":
        k = np.argmax(s_pos, axis=1)                                         # [P] the best frame
        hit = t_pos[np.arange(len(s_pos)), k]                                # [P]
        ok = (s_pos.max(axis=1)[None, :] >= t[:, None]) & hit[None, :]       # [T, P]
        return ok.mean(axis=1), fpr
    if rule != "first":
        raise ValueError(f"unknown scan rule {rule!r}")
    tpr = np.empty(len(t))
    for a in range(0, len(t), 256):                                          # [t, P, F] in chunks
        passing = s_pos[None, :, :] >= t[a:a + 256, None, None]
        k = np.argmax(passing, axis=2)                                       # first passing frame
        hit = np.take_along_axis(np.broadcast_to(t_pos, passing.shape), k[..., None], axis=2)[..., 0]
        tpr[a:a + 256] = (passing.any(axis=2) & hit).mean(axis=1)
    return tpr, fpr


def best_scan_threshold(s_pos, t_pos, s_neg, rule: str, decimals: int | None = THRESHOLD_DECIMALS):
    """(threshold, balanced accuracy, TPR, FPR) of :func:`scan_rates` maximising the scan-level balanced
    accuracy over the observed frame scores as thresholds (rounded down to ``decimals``; ties go to the
    lowest). NaNs when either side has no scan."""
    if len(s_pos) == 0 or len(s_neg) == 0:
        return float("nan"), float("nan"), float("nan"), float("nan")
    v = np.concatenate([s_pos.ravel(), s_neg.ravel()])
    cand = np.unique(v[np.isfinite(v)])
    if decimals is not None:
        cand = np.unique([floor_to(float(c), decimals) for c in cand])
    tpr, fpr = scan_rates(s_pos, t_pos, s_neg, cand, rule)
    bal = (tpr + 1.0 - fpr) / 2.0
    i = int(np.argmax(bal))
    return float(cand[i]), float(bal[i]), float(tpr[i]), float(fpr[i])


def study(df: pd.DataFrame, current, scans: pd.DataFrame | None = None, turns: int = 12,
          current_rule: str = "first") -> dict:
    """Figures of the module doc over the per-frame table ``df`` (goals without a positive view dropped);
    ``current`` = the verify config the study started from (TPR / FPR at its thresholds are reported too).
    With the scan table ``scans`` (``turns`` frames a scan) the thresholds and the scan rule are chosen at
    the scan level (:func:`scan_study`; the per-frame choice stays in ``chosen_per_frame``): the image mode
    is still the per-frame AUC's."""
    d = df[df["kind"] != "none"]
    ot = d[d["modality"].isin(["object", "text"])]
    im = d[d["modality"] == "image"]
    groups = {
        "object/sensor": (d[d["modality"] == "object"], "sensor", THRESHOLD_DECIMALS, float(current.text_threshold)),
        "text/sensor": (d[d["modality"] == "text"], "sensor", THRESHOLD_DECIMALS, float(current.text_threshold)),
        "object+text/sensor": (ot, "sensor", THRESHOLD_DECIMALS, float(current.text_threshold)),
        "image/embedding": (im, "sensor", THRESHOLD_DECIMALS, float(current.image_threshold)),
        "image/orb": (im, "orb_inliers", None, float(current.orb_min_inliers)),
    }
    if "sensor_instance" in d.columns:                # the segmenter ceiling (reads ground truth; reported only)
        groups[INSTANCE_GROUPS[0]] = (ot, "sensor_instance", THRESHOLD_DECIMALS, float(current.text_threshold))
        groups[INSTANCE_GROUPS[1]] = (im, "sensor_instance", THRESHOLD_DECIMALS, float(current.image_threshold))
    out = {}
    for name, (sub, col, dec, cur) in groups.items():
        s = summarize(sub, col, dec)
        v = sub[np.isfinite(sub[col].to_numpy(np.float64))]
        tpr, fpr = rates(v.loc[v["positive"], col], v.loc[~v["positive"], col], cur)
        s.update(current_threshold=cur, current_tpr=tpr, current_fpr=fpr)
        out[name] = s
    a_orb, a_emb = out["image/orb"]["auc"], out["image/embedding"]["auc"]
    mode = "embedding" if (np.isfinite(a_emb) and (not np.isfinite(a_orb) or a_emb > a_orb)) else "orb"
    chosen = {"text_threshold": out["object+text/sensor"]["threshold"], "image_mode": mode,
              "image_threshold": out["image/embedding"]["threshold"],
              "orb_min_inliers": int(out["image/orb"]["threshold"]) if np.isfinite(out["image/orb"]["threshold"]) else None}
    res = {"scores": out, "chosen": chosen}
    if scans is not None and len(scans):
        res["scans"], res["chosen"] = scan_study(scans, current, mode, int(turns), str(current_rule))
        res["chosen_per_frame"] = chosen
    return res


SCAN_GROUPS = {"object/sensor": (("object",), "sensor"), "text/sensor": (("text",), "sensor"),
               "object+text/sensor": (("object", "text"), "sensor"), "image/embedding": (("image",), "sensor"),
               "image/orb": (("image",), "orb_inliers")}
# The same sensor over the frame's instance masks (ground truth: a perfect segmenter's ceiling); reported
# beside the verifier's scores, never used for a choice.
INSTANCE_GROUPS = ("object+text/instance masks", "image/instance masks")
SCAN_INSTANCE_GROUPS = {INSTANCE_GROUPS[0]: (("object", "text"), "sensor_instance"),
                        INSTANCE_GROUPS[1]: (("image",), "sensor_instance")}
NEG_PASS_RATES = (0.5, 0.25)
ON_TARGET = {"sensor": "sensor_on_target", "orb_inliers": "orb_on_target", "sensor_instance": "sensor_instance_on_target"}


def scan_study(scans: pd.DataFrame, current, image_mode: str, turns: int, current_rule: str) -> tuple[dict, dict]:
    """Scan-level figures ({group: {rule: ...}}) and the choice made on them: per rule and group the
    threshold maximising scan balanced accuracy (:func:`best_scan_threshold`), with TPR / FPR at the
    configured thresholds and rule beside it; the rule is the one with the higher mean balanced accuracy
    over object + text and the image goals' mode (a tie keeps ``first``)."""
    cur_t = {"sensor": None, "orb_inliers": float(current.orb_min_inliers)}
    out = {}
    groups = dict(SCAN_GROUPS)
    if "sensor_instance" in scans.columns:
        groups.update(SCAN_INSTANCE_GROUPS)
    for name, (mods, col) in groups.items():
        sub = scans[scans["modality"].isin(mods)]
        onc = ON_TARGET[col]
        s_pos, t_pos = scan_matrix(sub[sub["positive"]], col, onc, turns)
        s_neg, _ = scan_matrix(sub[~sub["positive"]], col, onc, turns)
        cur = cur_t[col] if col == "orb_inliers" else float(current.image_threshold if mods == ("image",) else current.text_threshold)
        dec = None if col == "orb_inliers" else THRESHOLD_DECIMALS
        per = {"n_pos": int(len(s_pos)), "n_neg": int(len(s_neg)),
               "pos_on_target_best": float(t_pos[np.arange(len(s_pos)), np.argmax(s_pos, axis=1)].mean()) if len(s_pos) else None,
               "auc_max": roc_auc(s_pos.max(axis=1) if len(s_pos) else [], s_neg.max(axis=1) if len(s_neg) else []),
               # thresholds at which a wrong-candidate scan passes with probability 0.5 / 0.25 (quantiles of
               # the negative scans' best frame): the settings the navigation study compares
               "neg_pass_thresholds": {str(p): (floor_to(float(np.quantile(s_neg.max(axis=1), 1.0 - p)), dec)
                                                if dec is not None else float(np.quantile(s_neg.max(axis=1), 1.0 - p)))
                                       for p in NEG_PASS_RATES} if len(s_neg) else {}}
        for rule in SCAN_RULES:
            t, bal, tpr, fpr = best_scan_threshold(s_pos, t_pos, s_neg, rule, dec)
            ctpr, cfpr = scan_rates(s_pos, t_pos, s_neg, [cur], rule) if len(s_pos) and len(s_neg) else ([np.nan], [np.nan])
            per[rule] = {"threshold": t, "balanced_accuracy": bal, "tpr": tpr, "fpr": fpr, "current_threshold": cur,
                         "current_tpr": float(ctpr[0]), "current_fpr": float(cfpr[0])}
        out[name] = per
    img = "image/embedding" if image_mode == "embedding" else "image/orb"

    def score(rule):
        v = [out[g][rule]["balanced_accuracy"] for g in ("object+text/sensor", img)]
        return float(np.mean(v)) if all(np.isfinite(v)) else -np.inf

    rule = "best" if score("best") > score("first") else "first"
    ot, im = out["object+text/sensor"][rule], out[img][rule]
    chosen = {"scan_decision": rule, "text_threshold": ot["threshold"], "image_mode": image_mode,
              "image_threshold": im["threshold"] if image_mode == "embedding" else float(current.image_threshold),
              "orb_min_inliers": int(im["threshold"]) if image_mode == "orb" and np.isfinite(im["threshold"])
              else int(current.orb_min_inliers)}
    out["current_rule"] = current_rule
    return out, chosen
