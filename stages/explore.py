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
from pipeline.world.config import validate_explore, validate_scene
from pipeline.world.house import generate_house
from pipeline.world.render import camera_intrinsics
from pipeline.world.topdown import write_png

# goal settings and the query folder do not change the exploration
# version 3: GOAT-Core poses read w first / auto-detected, frames paired with pose lines by order
SPEC = StageSpec(name="explore", version=3, inputs=(), config=("scene", "explore"),
                 ignore=("scene.goals", "scene.queries_dir"))


def _recording(cfg):
    """The GOAT-Core recording layout of the scene (UserError naming every layout tried if absent).

    The one place explore resolves where its external input lives: ``run`` reads it, ``preflight``
    checks it and ``external_files`` fingerprints exactly the files it reads into the key.
    """
    return resolve_recording(resolve_path(cfg.paths.goat_core), cfg.scene)


def preflight(cfg) -> None:
    """Before any stage runs: valid scene / explore values, and a GOAT-Core scene's recording on disk
    (no model weights needed here)."""
    validate_scene(cfg.scene)
    validate_explore(cfg.explore)
    if cfg.scene.kind == "goat_core" and cfg.scene.full_id:
        _recording(cfg)


def external_files(cfg) -> list:
    """GOAT-Core scenes: the pose file and the kept colour and depth frames enter the key's fingerprint."""
    if cfg.scene.kind == "goat_core" and cfg.scene.full_id:
        return _recording(cfg).files()
    return []


def run(ctx: StageContext) -> dict:
    scene, ex = ctx.cfg.scene, ctx.cfg.explore
    if scene.kind == "procedural":
        house = generate_house(scene)
        res = explore_house(house, scene, ex, progress=ctx.progress)
        out = explore_outputs(house, res, scene)
    elif scene.kind == "goat_core":
        if not scene.full_id:
            raise UserError(f"scene {scene.name}: scene.full_id is empty; set it to the HM3D id, e.g. 00853-5cdEh9F2hJL")
        layout = _recording(ctx.cfg)
        cam = scene.camera
        rec = read_recording(layout, camera_intrinsics(cam, scaled=False), cam.resolution_scale,
                             (cam.depth_min, cam.depth_max), scene.pose_order, scene.upright_tol_deg,
                             progress=ctx.progress, depth_scale=scene.get("depth_scale"))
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
