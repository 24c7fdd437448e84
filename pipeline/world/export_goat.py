"""Export a scene's ``explore`` + ``goals`` artifacts as a GOAT-Core recording and query folder.

Usage (Hydra-style overrides select the scene; runs / reuses the two stages)::

    .venv/bin/python -m pipeline.world.export_goat out=/tmp/goat scene=tiny [other overrides]

writes the reference layout of ``../shared/goat-core/README.md``:
``<out>/dataset/<short>/{rgb,depth,local_pos.txt}`` (poses "idx qw qx qy qz px py pz", w first) and
``<out>/queries/<scene hash>/<episode>/<NN><category>/...``, where the scene id is ``scene.full_id``
or ``00000-<name>s<seed>`` for procedural scenes and ``<short>`` its lower-case short id
(:func:`pipeline.world.goat_core.short_id`), and prints the overrides that read the export back
as a GOAT-Core scene.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np

from pipeline.camera import Intrinsics
from pipeline.errors import UserError
from pipeline.store import confined
from pipeline.world.goat_core import scene_hash, short_id, write_queries, write_recording
from pipeline.world.tables import c2w_from_trajectory


def export_scene_id(scene) -> str:
    return str(scene.full_id) if scene.full_id else f"00000-{scene.name}s{int(scene.seed)}"


#: a scene id names folders under ``out`` (``dataset/<short>``, ``queries/<hash>``): no '/', '..' or spaces
SCENE_ID_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,127}")


def export_artifacts(explore, goals, out: str | Path, scene_id: str) -> dict:
    """Write the GOAT-Core layout from an explore and a goals :class:`pipeline.store.Artifact`.

    Every folder written is confined to ``out`` (a scene id or category that would lead outside it
    is a one-line UserError before anything is written)."""
    out = Path(out)
    if not SCENE_ID_RE.fullmatch(str(scene_id)):
        raise UserError(f"export scene id {scene_id!r} (scene.full_id, or 00000-<scene.name>s<seed>) is not a valid "
                        f"folder name: use letters, digits, '_' or '-'")
    rec_dir = confined(out, out / "dataset" / short_id(scene_id).lower(), "export folder")
    q_dir = confined(out, out / "queries" / scene_hash(scene_id), "export folder")
    fr = explore.zarr("frames")
    rgb, depth = np.asarray(fr["rgb"]), np.asarray(fr["depth"]).astype(np.float32)
    c2w = c2w_from_trajectory(explore.arrow("trajectory"))
    rec = write_recording(rec_dir, rgb, depth, c2w)
    rows = goals.arrow("goals").to_pylist()
    gi = goals.zarr("goal_images")
    images = np.asarray(gi["rgb"]) if "rgb" in gi and gi["rgb"].shape[0] else None
    q = write_queries(q_dir, rows, images)
    return {"recording": rec, "queries": q, "intrinsics": Intrinsics.from_dict(explore.attrs["intrinsics"])}


def main(argv: list[str] | None = None) -> int:
    from pipeline.runner import compose, run_target

    argv = list(sys.argv[1:] if argv is None else argv)
    outs = [a for a in argv if a.startswith("out=")]
    if not outs:
        print("usage: python -m pipeline.world.export_goat out=DIR [scene=tiny] [hydra overrides]", file=sys.stderr)
        return 2
    out = Path(outs[-1].split("=", 1)[1]).expanduser().resolve()
    overrides = [a for a in argv if not a.startswith("out=")]
    try:
        from pipeline.overrides import check_overrides

        check_overrides(overrides)  # one line for an unknown key, group option or bad value
        cfg = compose(overrides)
        arts = run_target(cfg, "explore")
        arts.update(run_target(cfg, "goals"))
        sid = export_scene_id(cfg.scene)
        res = export_artifacts(arts["explore"], arts["goals"], out, sid)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    intr = res["intrinsics"]
    print(f"wrote recording {res['recording']}\nwrote queries   {res['queries']}")
    print("read it back with:\n  .venv/bin/python -m pipeline stage=goals scene=5cd "
          f"scene.name={cfg.scene.name}_goat scene.full_id={sid} paths.goat_core={out} "
          f"scene.queries_dir={out / 'queries'} scene.camera.width={intr.width} scene.camera.height={intr.height} "
          f"scene.camera.fx={intr.fx} scene.camera.fy={intr.fy} scene.camera.cx={intr.cx} scene.camera.cy={intr.cy} "
          f"scene.camera.resolution_scale=1.0 scene.goals.camera.width={intr.width} "
          f"scene.goals.camera.height={intr.height} scene.goals.camera.resolution_scale=1.0")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
