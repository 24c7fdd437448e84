"""Browser viewer: artifacts -> first frame, and query -> markers (``make bench ARGS=only=viewer``).

``main(quick)`` makes sure the scene's artifacts exist (running the pipeline up to ``localize``
when they do not; the viewer itself computes nothing), then measures in this process with the
system Chromium (software WebGL, SwiftShader):

* startup: opening the artifacts (key resolution, reads, the goal encoder and both indexes),
  starting the server and sending the scene, and the browser's first settled frame with the
  splats drawn (the tests' code path, :func:`pipeline.viewer.shot.session`); ``first frame`` is
  the sum, from opening the artifacts to that frame;
* query latency: :meth:`Viewer.run_query` on every goal of the house's goal set and on a few
  free texts: text or image encoding, both methods' look-up, hit / miss, and the markers drawn
  into the server's scene (median and p95 ms); plus one query from the browser (button click ->
  markers in the scene state).

Target: query -> markers within 200 ms on the demo house, text encoding included.
Quick mode: the tiny house with every group's fast profile.
"""

from __future__ import annotations

import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

from pipeline.studies import bench_results

ROOT = Path(__file__).resolve().parents[1]
QUERY_TARGET_MS = 200.0
NOTE = (" The browser round trip (Playwright click -> websocket -> markers in the server's scene) is dominated by the headless page's main thread, which software WebGL keeps busy redrawing the splats.")
FREE_TEXTS = ("a sofa", "something to sit on", "the kitchen sink", "a plant in a pot", "a bed with a blanket")


def fast_overrides(scene: str = "tiny") -> list[str]:
    return [f"scene={scene}", "profile=fast"]      # every group's fast option (conf/profile/fast.yaml)


def measure(overrides: list[str]) -> dict:
    from pipeline import runner
    from pipeline.viewer.shot import session

    cfg = runner.compose(overrides + ["runtime.progress=false", "view.port=0"])
    runner.configure_threads(cfg)
    t0 = time.perf_counter()
    runner.run_target(cfg, "localize", report=lambda s: None)
    build_s = time.perf_counter() - t0
    r = session(cfg, overrides, None)       # the docs' screenshot is `make view-shot`'s
    viewer = r.pop("viewer")
    try:
        per = {"text": [], "object": [], "image": [], "free": []}
        draw = []
        goals = viewer.data.goals
        for gid, mod in zip(goals["goal_id"], goals["modality"]):
            if "scorable" in goals and not bool(goals.loc[goals["goal_id"] == gid, "scorable"].iloc[0]):
                continue
            t = time.perf_counter()
            viewer.run_query(goal_id=gid)
            per[mod].append((time.perf_counter() - t) * 1e3)
            draw.append(viewer.state.last_draw_ms)
        for text in FREE_TEXTS:
            t = time.perf_counter()
            viewer.run_query(text=text)
            per["free"].append((time.perf_counter() - t) * 1e3)
    finally:
        viewer.stop()
    allq = [v for vs in per.values() for v in vs]
    q = lambda v, p: float(np.percentile(v, p)) if v else None  # noqa: E731
    return {
        "overrides": overrides, "artifacts_build_or_check_s": round(build_s, 2),
        "open_s": round(r["open_s"], 2), "start_s": round(r["start_s"] - r["open_s"], 2),
        "browser_frame_s": round(r["browser_frame_s"], 2), "first_frame_s": round(r["first_frame_s"], 2),
        "browser_query_ms": round(r["browser_query_ms"], 1), "n_gaussians": r["n_gaussians"], "n_entries": r["n_entries"],
        "query_ms": {k: {"n": len(v), "median": q(v, 50), "p95": q(v, 95)} for k, v in per.items()},
        "query_ms_all": {"n": len(allq), "median": q(allq, 50), "p95": q(allq, 95)},
        "draw_ms_median": statistics.median(draw) if draw else None,
        "load_1min": round(os.getloadavg()[0], 1), "screenshot": r["screenshot"],
    }


def main(quick: bool = False, results_dir: Path | None = None) -> str:
    overrides = fast_overrides("tiny") if quick else ["scene=demo"]
    out_dir = bench_results(results_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    res = measure(overrides)
    res["quick"] = quick
    (out_dir / "viewer.json").write_text(json.dumps(res, indent=2, sort_keys=True))
    scene = overrides[0].split("=")[1]
    a = res["query_ms_all"]
    lines = [f"## Browser viewer ({scene}{', quick' if quick else ''})", "",
             f"{res['n_gaussians']} Gaussians, {res['n_entries']} memory entries; headless system Chromium with software "
             f"WebGL (SwiftShader); 1-minute load average {res['load_1min']} at the end.", "",
             "| measure | value |", "|---|---|",
             f"| open artifacts (keys, reads, encoder, indexes) | {res['open_s']} s |",
             f"| start server, send scene | {res['start_s']} s |",
             f"| browser: navigation -> first settled frame | {res['browser_frame_s']} s |",
             f"| **artifacts -> first frame** | **{res['first_frame_s']} s** |",
             f"| query -> markers, all {a['n']} queries: median (p95) | {a['median']:.1f} ({a['p95']:.1f}) ms |"]
    for k, v in res["query_ms"].items():
        if v["n"]:
            lines.append(f"| ... {k} ({v['n']}): median (p95) | {v['median']:.1f} ({v['p95']:.1f}) ms |")
    lines += [f"| markers drawn (server side), median | {res['draw_ms_median']:.1f} ms |",
              f"| one query from the browser (click -> markers in the scene) | {res['browser_query_ms']} ms |", "",
              f"Target: query -> markers < {QUERY_TARGET_MS:.0f} ms, encoding included "
              f"({'met' if a['median'] is not None and a['median'] < QUERY_TARGET_MS else 'NOT met'} at the median). "
              "Query = encoding + both methods' look-up + hit / miss + markers into the scene; the browser's own "
              "redraw is not included."
              + NOTE]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    import sys

    print(main(quick="--quick" in sys.argv))
