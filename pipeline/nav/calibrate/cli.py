"""Command line of the verifier calibration: ``python -m pipeline.nav.calibrate [houses=2,3,4] [scene=eval_house]
[out=DIR | publish=true] [overrides ...]`` (module doc of :mod:`pipeline.nav.calibrate`)."""

from __future__ import annotations

import os
import sys
import time

import pandas as pd

from pipeline.errors import UserError
from pipeline.nav.calibrate.frames import calibrate_house
from pipeline.nav.calibrate.report import house_counts, summary_markdown
from pipeline.nav.calibrate.stats import quantiles, study
from pipeline.studies import OUT_OPTS, OUT_USAGE, answer_help, dev_study_args, study_out, write_json, write_text

CLI_OPTS = ("houses", "scene", *OUT_OPTS)
USAGE = f"""usage: python -m pipeline.nav.calibrate [options] [hydra overrides ...]   (make calibrate-verify ARGS='...')

Dev-house calibration of the navigation verifier: rendered views of every goal's targets (positives) and of
other objects and rooms (negatives), scored by the verifier; per modality ROC AUC and the balanced-accuracy
threshold, per frame and per scan; writes verify_calibration.{{json,md,parquet}}.

options:
  houses=2,3,4     dev house seeds (default: the study houses of conf/tune/lagmemo.yaml)
  scene=NAME       the scene config (default: the study's, eval_house)
{OUT_USAGE}
settings: nav.calibrate.* and nav.verify.* (conf/nav/default.yaml); docs/navigation.md
"""


def validate_calibrate(c) -> None:
    """One-line UserError for ``nav.calibrate`` values the study cannot use."""
    checks = [
        (int(c.pos_frames) >= 1, f"nav.calibrate.pos_frames={c.pos_frames} must be >= 1"),
        (int(c.neg_instances) >= 0 and int(c.room_frames) >= 0, "nav.calibrate.neg_instances / room_frames must be >= 0"),
        (int(c.neg_instances) + int(c.room_frames) >= 1, "nav.calibrate needs at least one negative (neg_instances + room_frames >= 1)"),
        (0 < float(c.dist_min_m) <= float(c.dist_max_m), "nav.calibrate.dist_min_m must satisfy 0 < dist_min_m <= dist_max_m"),
        (0 < float(c.min_visible_frac) <= 1, f"nav.calibrate.min_visible_frac={c.min_visible_frac} must be in (0, 1]"),
        (0 <= float(c.max_target_frac) < float(c.min_visible_frac),
         "nav.calibrate.max_target_frac must satisfy 0 <= max_target_frac < min_visible_frac"),
        (int(c.tries) >= 1 and int(c.max_goals) >= 0, "nav.calibrate.tries must be >= 1 and max_goals >= 0"),
        (int(c.scan_pos) >= 1 and int(c.scan_neg) >= 1, "nav.calibrate.scan_pos / scan_neg must be >= 1"),
    ]
    for ok, msg in checks:
        if not ok:
            raise UserError(f"calibrate: {msg} (set it in conf/nav/default.yaml or on the command line)")


def main(argv: list[str]) -> int:
    if answer_help(argv, USAGE):
        return 0

    from omegaconf import OmegaConf

    from pipeline import runner
    from pipeline.eval.results import machine
    from pipeline.nav.config import validate_nav

    try:
        opts, extra, scene, houses = dev_study_args(argv, CLI_OPTS, "calibrate")
        dest = study_out(opts, runner.compose(extra).paths.artifacts)
        out = dest.path
        out.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        frames, scans, kp_f, kp_p, per_house, cfg = [], [], [], [], {}, None
        for h in houses:
            cfg = runner.compose([f"scene={scene}", f"scene.seed={h}", *extra, "runtime.progress=false"])
            validate_nav(cfg.nav)
            validate_calibrate(cfg.nav.calibrate)
            runner.configure_threads(cfg)
            arts = runner.run_target(cfg, "goals", report=lambda s: None)
            df, kp, sc = calibrate_house(cfg, arts)
            df.insert(0, "house", int(h))
            frames.append(df)
            if len(sc):
                sc.insert(0, "house", int(h))
                sc["scan"] += sum(int(x["scan"].nunique()) for x in scans)     # unique over houses
                scans.append(sc)
            kp_f += kp["frames"]
            kp_p += kp["pictures"]
            per_house[str(h)] = house_counts(df)
        df = pd.concat(frames, ignore_index=True)
        scans = pd.concat(scans, ignore_index=True) if scans else pd.DataFrame()
        if not (df["kind"] != "none").any():
            raise UserError("calibrate: no goal got a positive view; lower nav.calibrate.min_visible_frac or widen "
                            "dist_min_m / dist_max_m")
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    res = {"scene": scene, "houses": houses, "overrides": extra,
           "resolution": f"{int(cfg.scene.camera.width * cfg.scene.camera.resolution_scale)}x"
                         f"{int(cfg.scene.camera.height * cfg.scene.camera.resolution_scale)}",
           "orb_upscale": float(cfg.nav.verify.orb_upscale), "orb_features": int(cfg.nav.verify.orb_features),
           "calibrate": OmegaConf.to_container(cfg.nav.calibrate, resolve=True),
           "verify_start": OmegaConf.to_container(cfg.nav.verify, resolve=True),
           "scan_turns": int(cfg.nav.scan_turns), "indexing_m": float(cfg.nav.indexing_m),
           "study": study(df, cfg.nav.verify, scans, int(cfg.nav.scan_turns), str(cfg.nav.scan_decision)),
           "orb_keypoints": {"frames": quantiles(kp_f), "pictures": quantiles(kp_p)},
           "per_house": per_house, "machine": machine(), "seconds": round(time.perf_counter() - t0, 1)}
    md = summary_markdown(res)
    tmp = out / "verify_calibration.parquet.tmp"
    df.to_parquet(tmp, index=False)
    os.replace(tmp, out / "verify_calibration.parquet")
    if len(scans):
        tmp = out / "verify_calibration_scans.parquet.tmp"
        scans.to_parquet(tmp, index=False)
        os.replace(tmp, out / "verify_calibration_scans.parquet")
    write_json(out / "verify_calibration.json", res)
    write_text(out / "verify_calibration.md", md)
    print(md)
    print(f"written: {out / 'verify_calibration.md'} (.json, .parquet){' [published]' if dest.publish else ''}")
    return 0
