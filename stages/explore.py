"""Stage `explore`: frames, trajectory and maps of one exploration of the scene.

Procedural scenes (``scene.kind=procedural``): generate the house from ``scene.seed``, run
frontier exploration and render every step. GOAT-Core scenes (``scene.kind=goat_core``): read
the recording under ``paths.goat_core`` (:func:`pipeline.world.goat_core.resolve_recording`).
Writes ``frames.zarr``, ``trajectory.parquet``, ``instances.parquet`` (procedural), ``map.zarr``,
``topdown.png`` and attrs (intrinsics, depth_range, source, floor_y; GOAT-Core also pose_order,
pose_lines_ignored); see docs/architecture.md and docs/world.md.
"""

from __future__ import annotations

from pipeline.config import resolve_path
from pipeline.errors import UserError
from pipeline.runner import StageContext, StageSpec
from pipeline.world.explore import explore_house, explore_outputs, recording_outputs
from pipeline.world.goat_core import read_recording, resolve_recording
from pipeline.world.house import generate_house
from pipeline.world.render import camera_intrinsics
from pipeline.world.topdown import write_png

# goal settings and the query folder do not change the exploration
# version 3: GOAT-Core poses read w first / auto-detected, frames paired with pose lines by order
SPEC = StageSpec(name="explore", version=3, inputs=(), config=("scene", "explore"),
                 ignore=("scene.goals", "scene.queries_dir"))


def preflight(cfg) -> None:
    """Before any stage runs: a GOAT-Core scene's recording must be on disk (no model weights needed here)."""
    if cfg.scene.kind == "goat_core" and cfg.scene.full_id:
        resolve_recording(resolve_path(cfg.paths.goat_core), cfg.scene)


def run(ctx: StageContext) -> dict:
    scene, ex = ctx.cfg.scene, ctx.cfg.explore
    if scene.kind == "procedural":
        house = generate_house(scene)
        res = explore_house(house, scene, ex, progress=ctx.progress)
        out = explore_outputs(house, res, scene)
    elif scene.kind == "goat_core":
        layout = resolve_recording(resolve_path(ctx.cfg.paths.goat_core), scene)
        cam = scene.camera
        rec = read_recording(layout, camera_intrinsics(cam, scaled=False), cam.resolution_scale,
                             (cam.depth_min, cam.depth_max), scene.pose_order, scene.upright_tol_deg,
                             progress=ctx.progress)
        out = recording_outputs(rec, scene, ex)
        out["attrs"].update(pose_order=rec.pose_order, pose_lines_ignored=rec.poses_ignored)
    else:
        raise UserError(f"scene.kind={scene.kind!r} is not known; use 'procedural' or 'goat_core'")

    ctx.out.write_arrays("frames", out["frames"])
    ctx.out.write_table("trajectory", out["trajectory"])
    if out.get("instances") is not None:
        ctx.out.write_table("instances", out["instances"])
    ctx.out.write_arrays("map", out["map"], attrs=out["map_attrs"])
    write_png(ctx.out.file("topdown.png"), out["topdown"])
    ctx.out.attrs.update(out["attrs"])
    a = out["attrs"]
    return {k: a[k] for k in ("n_frames", "coverage", "collisions", "floor_area_m2", "n_instances") if k in a}
