"""Stage `explore`: frames, trajectory and maps of one exploration of the scene.

Procedural scenes (``scene.kind=procedural``): generate the house from ``scene.seed``, run
frontier exploration and render every step. GOAT-Core scenes (``scene.kind=goat_core``): read
the recording under ``paths.goat_core``. Writes ``frames.zarr``, ``trajectory.parquet``,
``instances.parquet`` (procedural), ``map.zarr``, ``topdown.png`` and attrs (intrinsics,
depth_range, source, floor_y); see docs/architecture.md and docs/world.md.
"""

from __future__ import annotations

from pipeline.config import resolve_path
from pipeline.errors import UserError
from pipeline.runner import StageContext, StageSpec
from pipeline.world.explore import explore_house, explore_outputs, recording_outputs
from pipeline.world.goat_core import read_recording, recording_dir
from pipeline.world.config import validate_explore, validate_scene
from pipeline.world.house import generate_house
from pipeline.world.render import camera_intrinsics
from pipeline.world.topdown import write_png

# goal settings and the query folder do not change the exploration
SPEC = StageSpec(name="explore", version=2, inputs=(), config=("scene", "explore"),
                 ignore=("scene.goals", "scene.queries_dir"))


def _recording(cfg):
    """The GOAT-Core recording folder of the scene (the reader's layout resolution; UserError if absent).

    The one place explore resolves where its external input lives: ``run`` reads it, ``preflight``
    checks it and ``external_files`` fingerprints it into the key.
    """
    return recording_dir(resolve_path(cfg.paths.goat_core), cfg.scene.full_id, cfg.scene.sequence)


def preflight(cfg) -> None:
    """Before any stage runs: valid scene / explore values, and a GOAT-Core scene's recording on disk."""
    validate_scene(cfg.scene)
    validate_explore(cfg.explore)
    if cfg.scene.kind == "goat_core" and cfg.scene.full_id:
        _recording(cfg)


def external_files(cfg) -> list:
    """GOAT-Core scenes read the recording folder (every file below it enters the key's fingerprint)."""
    if cfg.scene.kind == "goat_core" and cfg.scene.full_id:
        return [_recording(cfg)]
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
        folder = _recording(ctx.cfg)
        cam = scene.camera
        rec = read_recording(folder, camera_intrinsics(cam, scaled=False), cam.resolution_scale, scene.frame_stride,
                             scene.max_frames, (cam.depth_min, cam.depth_max), progress=ctx.progress)
        out = recording_outputs(rec, scene, ex)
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
