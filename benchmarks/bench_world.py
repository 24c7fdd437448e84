"""World benchmark: exploring and rendering the demo house at the default CPU resolution.

Targets: explore + render the demo house (160x120, GOAT-Core camera at 0.25x) in under 2 minutes
on 2 cores, and see at least 90 % of the navigable floor. Also timed: house generation, the
goal set (3 x 20 subtasks with 20 rendered goal images), the renderer alone (frames per second)
and the coverage over a few other seeds. Library calls only (no artifact cache), so every figure
is a fresh computation. Quick mode: the two-room ``tiny`` house and one extra seed.
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from pipeline.studies import bench_results

ROOT = Path(__file__).resolve().parents[1]


def _scene(quick: bool, seed: int = 0):
    from pipeline.world.config import SceneConfig

    if quick:
        sc = SceneConfig(name="tiny", seed=seed, n_rooms=2, area_m2=30.0, aspect_max=1.4, wall_objects_per_room=1)
        sc.camera.resolution_scale = 0.125
        sc.goals.camera.resolution_scale = 0.125
        return sc
    return SceneConfig(seed=seed)


def main(quick: bool = False, results_dir: Path | None = None) -> str:
    from pipeline.world.config import ExploreConfig
    from pipeline.world.explore import explore_house
    from pipeline.world.goals import generate_goals
    from pipeline.world.house import generate_house
    from pipeline.world.render import Renderer, camera_intrinsics

    sc = _scene(quick)
    ex = ExploreConfig()
    t0 = time.perf_counter()
    house = generate_house(sc)
    t_house = time.perf_counter() - t0

    t0 = time.perf_counter()
    res = explore_house(house, sc, ex, progress=False)
    t_explore = time.perf_counter() - t0

    intr = camera_intrinsics(sc.camera)
    r = Renderer.from_house(house)
    n = min(100, len(res.c2w))
    t0 = time.perf_counter()
    for c2w in res.c2w[:n]:
        r.render(c2w, intr, (sc.camera.depth_min, sc.camera.depth_max))
    fps = n / (time.perf_counter() - t0)

    t0 = time.perf_counter()
    rows, imgs = generate_goals(house, sc, progress=False)
    t_goals = time.perf_counter() - t0

    seeds = [1] if quick else [1, 2, 3]
    other = []
    for s in seeds:
        sc_s = _scene(quick, s)
        h = generate_house(sc_s)
        t1 = time.perf_counter()
        rs = explore_house(h, sc_s, ex, progress=False)
        other.append({"seed": s, "coverage": rs.coverage, "frames": len(rs.actions), "seconds": time.perf_counter() - t1,
                      "rooms": len(h.rooms), "area_m2": h.floor_area})

    df = house.instances_table()
    objs = df[~df.is_structure]
    out = {
        "scene": sc.name, "quick": quick, "resolution": [intr.width, intr.height],
        "rooms": len(house.rooms), "floor_area_m2": house.floor_area, "instances": int(len(objs)),
        "categories": int(objs.category.nunique()),
        "house_seconds": t_house, "explore_seconds": t_explore, "frames": len(res.actions),
        "coverage": res.coverage, "collisions": res.collisions, "stop_reason": res.stop_reason,
        "render_fps": fps, "goals_seconds": t_goals, "goals": len(rows), "goal_images": int(len(imgs["rgb"])),
        "other_seeds": other, "cpu_count": os.cpu_count(), "machine": platform.platform(),
        "targets": {"explore_seconds_max": 120.0, "coverage_min": 0.90},
    }
    out_dir = bench_results(results_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "world.json").write_text(json.dumps(out, indent=2))
    ok_t = "yes" if t_explore < 120 else "NO"
    ok_c = "yes" if res.coverage >= 0.9 else "NO"
    lines = [
        "## World: procedural house, ray-cast sensor, frontier exploration",
        "",
        f"Scene `{sc.name}` (seed 0): {len(house.rooms)} rooms, {house.floor_area:.0f} m^2, {len(objs)} object "
        f"instances of {objs.category.nunique()} categories; camera {intr.width}x{intr.height}.",
        "",
        "| measure | value | target |",
        "|---|---|---|",
        f"| house generation | {t_house:.2f} s | |",
        f"| explore + render ({len(res.actions)} frames) | {t_explore:.1f} s | < 120 s ({ok_t}) |",
        f"| coverage of navigable floor | {100 * res.coverage:.1f} % | >= 90 % ({ok_c}) |",
        f"| renderer alone | {fps:.0f} frames/s | |",
        f"| goals (60 subtasks, {len(imgs['rgb'])} goal images) | {t_goals:.1f} s | |",
        f"| collisions / stop | {res.collisions} / {res.stop_reason} | |",
        "",
        "Other seeds: " + ", ".join(f"seed {o['seed']}: {100 * o['coverage']:.1f} % in {o['frames']} frames "
                                    f"({o['seconds']:.0f} s, {o['rooms']} rooms, {o['area_m2']:.0f} m^2)" for o in other),
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    print(main(quick="--quick" in sys.argv))
