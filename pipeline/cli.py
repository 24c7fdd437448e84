"""The Hydra task function: dispatches run / status / clean and turns every failure into one line.

Exit codes: 2 for a :class:`UserError` (bad input or config), 3 for anything else (a stage's
own failure, an OSError such as a full disk or a read-only store, a bug), 130 on Ctrl-C.
``runtime.debug=true`` re-raises instead, with the full traceback.
"""

from __future__ import annotations

import json
import logging
import sys
import time

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

import pipeline.config  # noqa: F401  (registers the structured schema)
from pipeline.config import CONF_DIR, resolve_path
from pipeline.errors import StageError, StageFailed, UserError, describe

log = logging.getLogger("pipeline")


def _print_status(rows: list[dict], leftovers: list[dict]) -> None:
    print(f"{'stage':<12} {'key':<17} {'cached':<7} {'size MB':>8} {'wall s':>8} {'peak MB':>8}")
    for r in rows:
        f = lambda v: "-" if v is None else v  # noqa: E731
        print(f"{r['stage']:<12} {r['key']:<17} {str(r['cached']):<7} {f(r['size_mb']):>8} {f(r['wall_s']):>8} {f(r['peak_rss_mb']):>8}")
    for r in rows:
        if r.get("problem"):
            print(f"damaged {r['stage']} {r['key']}: {r['problem']} (the next run, or `make clean`, moves it aside)")
    if not leftovers:
        return
    what = {"writing": "being written", "tmp": "leftover tmp dir", "corrupt": "damaged (moved aside)",
            "incomplete": "incomplete (no manifest)", "damaged": "damaged (bad manifest)"}
    print(f"\n{'kind':<22} {'size MB':>8}  path")
    for r in leftovers:
        who = f"  (pid {r.get('pid', '?')} on {r.get('host', '?')} since {r.get('start_time', '?')})" \
            if r["kind"] == "writing" else ""
        print(f"{what[r['kind']]:<22} {r['size_bytes'] / 1e6:>8.2f}  {r['path']}{who}")
    if any(r["kind"] != "writing" for r in leftovers):
        print("`make clean` removes the leftover, damaged and incomplete directories")


def _print_scores(arts: dict) -> dict:
    score = arts.get("score")
    if score is None:
        return {}
    df = score.table("scores")
    try:
        from pipeline.eval.report import format_scores_table

        text = format_scores_table(df)
    except ImportError:
        text = df.to_string(index=False)
    print(f"\nScores for scene {score.manifest.get('scene')} ({score.path}):\n{text}")
    return {f"{r.method}/{r.modality}": float(r.success) for r in df.itertuples()}


def _print_nav(arts: dict) -> None:
    art = arts.get("score_nav")
    if art is None:
        return
    from pipeline.nav.report import format_nav_table

    print(f"\nNavigation SR / SPL (%) for scene {art.manifest.get('scene')} ({art.path}):\n"
          f"{format_nav_table(art.table('scores'), art.attrs.get('reads_ground_truth'))}")


def output_lines(art) -> list[str]:
    """Where the target stage's report and plots are (its artifact folder: ``*.md``, ``*.png`` at any depth)."""
    if art is None:
        return []
    reports = sorted(art.path.glob("*.md"))
    plots = sorted(art.path.rglob("*.png"))
    lines = [f"report: {r}" for r in reports]
    if plots:
        names = ", ".join(p.relative_to(art.path).as_posix() for p in plots[:4]) + (", ..." if len(plots) > 4 else "")
        lines.append(f"plots:  {art.path} ({len(plots)}: {names})")
    if not lines:
        lines.append(f"artifacts: {art.path}")
    return lines


def _print_outputs(art) -> None:
    for line in output_lines(art):
        print(line)


def _run(cfg: DictConfig) -> None:
    from pipeline import runner

    runner.configure_threads(cfg)
    if cfg.command in ("run", "status", "clean"):
        from pipeline.store import check_root

        check_root(resolve_path(cfg.paths.artifacts))     # a root that is a file: one line, exit 2
    if cfg.command == "status":
        _print_status(*runner.status(cfg))
        return
    if cfg.command == "clean":
        from pipeline.store import Store

        from pipeline.runner import store_for

        dry = bool(cfg.clean.get("dry_run", False))
        verb = "would remove" if dry else "removing"

        def say(row: dict) -> None:  # printed before the directory is removed
            why = f" ({row['problem']})" if row.get("problem") else ""
            print(f"{verb} {row['kind']:<12} {row['size_bytes'] / 1e6:8.2f} MB  {row['path']}{why}", flush=True)

        removed = store_for(cfg).clean(scene=None if cfg.scene.name == "all" else str(cfg.scene.name),
                                       unreferenced=bool(cfg.clean.unreferenced), report=say, dry_run=dry)
        n = f"{len(removed)} director{'y' if len(removed) == 1 else 'ies'}"
        print(f"{n} would be removed (clean.dry_run=true: nothing was removed)" if dry else f"{n} removed")
        return
    if cfg.command == "view":
        from pipeline.viewer.app import serve

        serve(cfg, _task_overrides())
        return
    if cfg.command != "run":
        raise UserError(f"unknown command {cfg.command!r}; use run, status, clean or view")
    t0 = time.perf_counter()
    arts = runner.run_target(cfg)
    scores = _print_scores(arts)
    _print_nav(arts)
    elapsed = time.perf_counter() - t0
    print(f"\n{cfg.stage} for scene {cfg.scene.name}: {elapsed:.1f}s")
    _print_outputs(arts.get(str(cfg.stage)))
    _write_job_result(cfg, arts, scores, elapsed)


def _task_overrides() -> list[str]:
    try:
        return list(HydraConfig.get().overrides.task)
    except ValueError:
        return []


def _write_job_result(cfg: DictConfig, arts: dict, scores: dict, elapsed: float) -> None:
    """Each job leaves result.json in its Hydra output dir; the sweep callback tabulates them."""
    from pipeline.config import hydra_outputs_off

    try:
        hc = HydraConfig.get()
    except ValueError:
        return
    if hydra_outputs_off():             # no folder could take Hydra's outputs: write nothing
        return
    out = resolve_path(hc.runtime.output_dir) / "result.json"
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({
            "overrides": list(hc.overrides.task), "scene": str(cfg.scene.name), "stage": str(cfg.stage),
            "keys": {n: a.key for n, a in arts.items()}, "scores": scores, "seconds": round(elapsed, 2),
        }, indent=2))
    except OSError as e:
        try:                              # a full disk: no half-written result for the sweep summary to trip on
            out.unlink(missing_ok=True)
        except OSError:
            pass
        log.warning("could not write %s (%s)", out, e.strerror or e)


def _stop_zarr_io_thread(timeout_s: float = 10.0) -> None:
    """Stop zarr's background event loop before interpreter exit: its own atexit hook waits only 0.2 s
    for the thread and then raises "Cannot close a running event loop" (seen on a loaded 2-core machine)."""
    try:
        from zarr.core import sync

        if sync.loop[0] is not None and sync.iothread[0] is not None and sync.iothread[0].is_alive():
            with sync._get_lock():
                sync.loop[0].call_soon_threadsafe(sync.loop[0].stop)
                sync.iothread[0].join(timeout=timeout_s)
                if not sync.iothread[0].is_alive():      # zarr starts a fresh loop if it is used again
                    sync.loop[0].close()
                    sync.loop[0] = None
                    sync.iothread[0] = None
    except Exception:  # best effort: never turn a finished run into a failure
        pass


@hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")
def app(cfg: DictConfig) -> None:
    logging.getLogger().setLevel(str(cfg.runtime.log_level).upper())
    try:
        try:
            _run(cfg)
        finally:
            _stop_zarr_io_thread()
    except Exception as e:
        if cfg.runtime.debug:
            raise
        if isinstance(e, UserError):
            print(f"error: {e}", file=sys.stderr)
            sys.exit(2)
        if isinstance(e, (StageError, StageFailed)):
            print(f"stage failed: {e}", file=sys.stderr)
        else:
            print(f"error: {describe(e)}; rerun with runtime.debug=true for the traceback", file=sys.stderr)
        sys.exit(3)
    except KeyboardInterrupt:
        print("interrupted: the cache is still valid; rerun to continue", file=sys.stderr)
        sys.exit(130)
