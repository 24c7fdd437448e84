"""Stage `goals`: the multi-modal goal set of the scene.

Procedural scenes: regenerate the house from ``scene.seed`` and draw GOAT-Core-style goals
(:func:`pipeline.world.goals.generate_goals`). GOAT-Core scenes: read the real query folders
under ``scene.queries_dir`` (:func:`pipeline.world.goat_core.read_queries`); image goals whose
image file is absent are kept with ``scorable = false`` and a note. Writes ``goals.parquet``,
``goal_images.zarr`` and attrs (goal-camera ``intrinsics``, counts).
"""

from __future__ import annotations

import numpy as np

from pipeline.config import resolve_path
from pipeline.errors import UserError
from pipeline.runner import StageContext, StageSpec
from pipeline.world.goals import duplicate_count, generate_goals
from pipeline.world.config import validate_scene
from pipeline.world.goat_core import queries_scene_dir, queries_to_goals, read_queries
from pipeline.world.house import generate_house
from pipeline.world.render import camera_intrinsics
from pipeline.world.tables import goals_table

# the recording's depth unit does not change the goals
SPEC = StageSpec(name="goals", version=5, inputs=(), config=("scene",), ignore=("scene.depth_scale",))


def preflight(cfg) -> None:
    """Before any stage runs: valid scene values, and a GOAT-Core scene's query folder on disk."""
    validate_scene(cfg.scene)
    if cfg.scene.kind == "goat_core" and cfg.scene.full_id:
        queries_scene_dir(resolve_path(cfg.scene.queries_dir), cfg.scene.full_id)


def external_files(cfg) -> list:
    """GOAT-Core scenes read the scene's query folder (every file below it enters the key's fingerprint)."""
    if cfg.scene.kind == "goat_core" and cfg.scene.full_id:
        return [queries_scene_dir(resolve_path(cfg.scene.queries_dir), cfg.scene.full_id)]
    return []


def run(ctx: StageContext) -> dict:
    scene = ctx.cfg.scene
    intr = camera_intrinsics(scene.goals.camera)
    attrs = {"intrinsics": intr.to_dict()}
    if scene.kind == "procedural":
        house = generate_house(scene)
        rows, arrays = generate_goals(house, scene, progress=ctx.progress)
        attrs["source"] = "procedural"
    elif scene.kind == "goat_core":
        if not scene.full_id:
            raise UserError(f"scene {scene.name}: scene.full_id is empty; set it to the HM3D id, e.g. 00853-5cdEh9F2hJL")
        queries = read_queries(resolve_path(scene.queries_dir), scene.full_id)
        rows, imgs = queries_to_goals(queries, (intr.width, intr.height))
        n = 0 if imgs["rgb"] is None else len(imgs["rgb"])
        H, W = intr.height, intr.width
        arrays = {"rgb": imgs["rgb"] if n else np.zeros((0, H, W, 3), np.uint8),
                  "depth": np.zeros((n, H, W), np.float16),          # real goal images carry no depth
                  "instance": np.full((n, H, W), -1, np.int32),
                  "c2w": np.full((n, 4, 4), np.nan)}                  # viewpoint unknown
        attrs.update(source="goat_core", queries_dir=str(resolve_path(scene.queries_dir)),
                     missing_images=int(imgs["missing_images"]))
    else:
        raise UserError(f"scene.kind={scene.kind!r} is not known; use 'procedural' or 'goat_core'")
    ctx.out.write_table("goals", goals_table(rows))
    ctx.out.write_arrays("goal_images", arrays)
    counts = {m: sum(r["modality"] == m for r in rows) for m in ("object", "text", "image")}
    attrs.update(n_goals=len(rows), counts=counts, n_unscorable=sum(not r["scorable"] for r in rows),
                 n_duplicates=duplicate_count(rows))
    ctx.out.attrs.update(attrs)
    return {"n_goals": len(rows), **{f"n_{m}": c for m, c in counts.items()}, "n_unscorable": attrs["n_unscorable"],
            "n_duplicates": attrs["n_duplicates"]}
