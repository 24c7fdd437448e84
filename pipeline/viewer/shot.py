"""Screenshots of the viewer in headless Chromium, by the tests' code path (``make view-shot SCENE=demo``).

``python -m pipeline.viewer.shot scene=demo [out=docs/img/viewer_demo.png] [goal=<goal_id>] [text=...]
[wait=300] [settle=0.05] [<hydra overrides>]`` opens the viewer over the cached artifacts, waits for the first settled
frame, runs one query (by default the goal set's first scorable object goal) and saves the
screenshot with its markers. Exit 2 with one line when artifacts or Chromium are missing.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from pipeline.errors import UserError

ROOT = Path(__file__).resolve().parents[2]


def default_goal(goals) -> str | None:
    """The first scorable object goal (else the first scorable goal) of a goal set."""
    g = goals[goals["scorable"].astype(bool)] if "scorable" in goals else goals
    obj = g[g["modality"] == "object"]
    return str((obj if len(obj) else g)["goal_id"].iloc[0]) if len(g) else None


def session(cfg, overrides: list[str], out: Path | None = None, goal_id: str | None = None, text: str | None = None,
            wait_s: float = 300.0, settle: float = 0.05) -> dict:
    """Open the viewer and a browser on it; time artifacts -> first frame, and one typed or picked query
    (browser action -> markers in the server's scene state). Saves the final screenshot to ``out``."""
    from pipeline.viewer.app import open_viewer
    from pipeline.viewer.browser import browser_page, open_viewer_page, save_png, screenshot, type_query

    t0 = time.perf_counter()
    viewer = open_viewer(cfg, overrides)
    t_open = time.perf_counter() - t0
    viewer.start()
    t_start = time.perf_counter() - t0
    try:
        with browser_page() as page:
            first, t_frame = open_viewer_page(page, viewer.url, timeout_s=wait_s, settle=settle)
            n0 = viewer.state.n_queries
            t1 = time.perf_counter()
            if text:
                type_query(page, text)
            else:
                gid = goal_id or default_goal(viewer.data.goals)
                if gid is None:
                    raise UserError(f"scene {cfg.scene.name} has no scorable goal; pass text=... instead")
                choice = next(c for c in viewer._goal_choices() if c.split(" | ")[0] == gid)
                viewer._goal.value = choice
                page.wait_for_timeout(300)
                page.get_by_role("button", name="Run goal").click()
            while viewer.state.n_queries == n0 and time.perf_counter() - t1 < wait_s:
                time.sleep(0.01)
            t_query = time.perf_counter() - t1
            page.wait_for_timeout(2000)
            img = screenshot(page)
            if out is not None:
                save_png(img, out)
        res = viewer.state.result
        return {"open_s": t_open, "start_s": t_start, "first_frame_s": t_start + t_frame, "browser_frame_s": t_frame,
                "browser_query_ms": t_query * 1e3, "query": res.text if res else None,
                "lines": list(viewer.state.lines), "n_gaussians": viewer.data.n, "n_entries": len(viewer.data.entries),
                "screenshot": str(out) if out else None, "viewer": viewer}
    except BaseException:
        viewer.stop()
        raise


def main(argv: list[str]) -> int:
    from pipeline.runner import compose

    opts = {a.split("=", 1)[0]: a.split("=", 1)[1] for a in argv if a.split("=", 1)[0] in ("out", "goal", "text", "wait", "settle")}
    overrides = [a for a in argv if a.split("=", 1)[0] not in opts]
    try:
        cfg = compose(overrides + ["view.port=0"])
        out = Path(opts.get("out", ROOT / "docs" / "img" / f"viewer_{cfg.scene.name}.png"))
        r = session(cfg, overrides, out, opts.get("goal"), opts.get("text"), float(opts.get("wait", 300)),
                    float(opts.get("settle", 0.05)))
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except TimeoutError as e:
        print(f"error: {e}; a slow (software) WebGL needs longer: pass wait=<seconds> or settle=<fraction>",
              file=sys.stderr)
        return 3
    r.pop("viewer").stop()
    print(f"wrote {r['screenshot']} (query {r['query']!r}: {'; '.join(r['lines'])}; first frame "
          f"{r['first_frame_s']:.1f}s after opening the artifacts)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
