"""The viewer over the tiny house's artifacts, in a real headless Chromium (system package, Playwright).

Slow (``make test-slow``): the module builds the tiny house's artifacts with the real pipeline
(about a minute on 2 cores) and software WebGL needs tens of seconds for the first frame.
"""

import os
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline.runner import compose, run_target
from pipeline.viewer.app import open_viewer
from pipeline.viewer.text import md_text
from pipeline.viewer.browser import (browser_page, canvas_crop, changed_fraction, chromium_path, distinct_colours,
                                     open_viewer_page, screenshot, type_query)

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def tiny_overrides(root) -> list[str]:
    return ["scene=tiny", "profile=fast", f"paths.artifacts={root}", "runtime.progress=false"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """(overrides, artifacts of every stage) of the tiny house, built with the real pipeline in a tmp root."""
    root = tmp_path_factory.mktemp("viewer_artifacts")
    ov = tiny_overrides(root)
    arts = run_target(compose(ov), "score", report=lambda s: None)
    return ov, arts


@pytest.fixture(scope="module")
def viewer(tiny):
    ov, _ = tiny
    v = open_viewer(compose(ov + ["view.port=0"]), ov)
    v.start()
    yield v
    v.stop()


def wait_for(pred, timeout_s: float = 30.0) -> bool:
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout_s:
        if pred():
            return True
        time.sleep(0.1)
    return False


def test_browser_draws_splats_and_a_typed_query_draws_top5(viewer):
    if chromium_path() is None:
        # `make install` as root installs Debian's chromium, so there its absence is a failure; a non-root
        # install cannot, and the browser check is skipped with the command that fixes it
        if os.geteuid() == 0:
            pytest.fail("no system Chromium although `make install` installs it as root: apt-get install -y chromium")
        pytest.skip("no system Chromium: sudo apt-get install -y chromium")
    assert viewer.url.startswith("http://127.0.0.1:")
    with browser_page() as page:
        first, _ = open_viewer_page(page, viewer.url)
        canvas = canvas_crop(page, first)
        assert canvas.size and distinct_colours(canvas) >= 200          # splats drawn, not a blank canvas
        type_query(page, "a sofa")
        assert wait_for(lambda: viewer.state.n_queries >= 1), "the typed query never reached the server"
        res = viewer.state.result
        assert res.text == "a sofa" and res.per_goal is None             # free text: no ground truth
        lag = next(m for m in viewer.engine.methods if m.startswith("lagmemo"))
        assert [r for r, _, _ in viewer.state.markers[lag]] == [1, 2, 3, 4, 5]
        for m in viewer.engine.methods:                                   # markers are the method's top-k
            top = res.top(m)
            assert [xyz for _, xyz, _ in viewer.state.markers[m]] == [tuple(map(float, p)) for p in
                                                                      top[["x", "y", "z"]].to_numpy()]
        assert len(viewer.state.lines) == len(viewer.engine.methods)
        page.wait_for_timeout(1000)
        assert wait_for(lambda: changed_fraction(first, screenshot(page)) > 0.002, 30), \
            "the second screenshot equals the first (markers / result not drawn)"


def test_viewer_queries_equal_localize_predictions(tiny, viewer):
    _, arts = tiny
    pred = arts["localize"].table("predictions")
    per_goal = arts["score"].table("per_goal")
    goals = arts["goals"].table("goals")
    scorable = goals[goals["scorable"].astype(bool)]
    assert len(scorable) > 0
    for modality in ("object", "text", "image"):
        assert (scorable["modality"] == modality).any()
    for gid in scorable["goal_id"]:
        res = viewer.run_query(goal_id=gid)
        for m in viewer.engine.methods:
            want = pred[(pred["method"] == m) & (pred["goal_id"] == gid)].sort_values("rank")
            got = res.top(m)
            assert got["rank"].tolist() == want["rank"].tolist()
            np.testing.assert_array_equal(got[["x", "y", "z", "score"]].to_numpy(), want[["x", "y", "z", "score"]].to_numpy())
            ok = bool(per_goal[(per_goal["method"] == m) & (per_goal["goal_id"] == gid)]["success"].iloc[0])
            line = next(s for s in viewer.state.lines if s.startswith(f"{m}:"))
            assert line.startswith(f"{m}: {'HIT' if ok else 'MISS'}")
        assert len(res.truth) >= 1                                      # true instances drawn for a procedural house


def test_picking_an_entry_shows_its_info(viewer):
    from pipeline.errors import UserError

    with pytest.raises(UserError, match="empty query"):
        viewer.run_query(text="   ")
    with pytest.raises(UserError, match="not a kept memory entry"):
        viewer.pick_entry(10**6)
    e = viewer.data.entries.iloc[0]
    info = viewer.pick_entry(int(e["entry"]))
    assert info["n_gaussians"] == int(e["n_gaussians"]) and viewer.state.picked_entry == int(e["entry"])
    assert len(info["labels"]) == min(int(viewer.view.n_labels), len(viewer._label_bank()[0]))
    assert "entry" in viewer._entry_md.content and any(t.label != "-" for t in viewer._thumbs)
    assert viewer.state.crops and all(c.max() > 0 for c in viewer.state.crops)   # the masks' pixels, not black
    for by in ("coarse", "fine"):
        c = viewer.gaussian_colours(by)
        ids = viewer.data.coarse if by == "coarse" else viewer.data.entry
        same = ids == ids[0]
        assert (c[same] == c[0]).all()                                  # one colour per cluster
        assert len(np.unique(c, axis=0)) == len(np.unique(ids))


def test_navigation_panel_absent_then_playing_tinys_navigate_artifact(tiny, viewer):
    """Without navigate artifacts the panel names the command; with them (built by the real pipeline, one
    method, one episode, two subtasks) the scene holds the trajectory nodes and the slider moves the agent
    along the logged poses."""
    ov, _ = tiny
    assert viewer.nav is None and "make navigate SCENE=tiny" in viewer.nav_missing
    assert viewer._nav_md.content == md_text(viewer.nav_missing)   # escaped: shown literally
    nav_ov = ["nav.method=lagmemo", "nav.max_episodes=1", "nav.max_subtasks=2"]
    arts = run_target(compose(ov + nav_ov), "score_nav", report=lambda s: None)
    sub, steps = arts["navigate"].table("subtasks"), arts["navigate"].table("steps")
    per = arts["score_nav"].table("per_subtask")
    assert len(sub) == 2
    v = open_viewer(compose(ov + nav_ov + ["view.port=0"]), ov + nav_ov)
    try:
        v.start()
        assert v.nav is not None and v.playback is not None                 # the first subtask is loaded
        names = set(v.state.nav["nodes"])
        assert {"path", "trail", "agent", "heading", "stop"} <= names
        row = sub.iloc[0]
        assert sum(n.startswith("candidate/") and not n.endswith("_label") for n in names) == len(row["candidates"])
        assert sum(n.startswith("scan/") for n in names) == len(row["scan_points"])
        assert any(n.startswith("target/") for n in names)
        s = steps[steps["goal_id"] == row["goal_id"]].sort_values("step")
        k = len(s) // 2
        v._nav_step.value = k                                              # the GUI slider
        assert v.state.nav["agent"][:2] == (float(s["x"].iloc[k - 1]), float(s["z"].iloc[k - 1]))
        ok = bool(per[per["goal_id"] == row["goal_id"]]["success"].iloc[0])
        assert ("SUCCESS" if ok else "MISS") in v.state.nav["line"]
        v._nav_subtask.value = str(int(sub.iloc[1]["subtask"]))           # the subtask picker
        assert v.state.nav["goal_id"] == sub.iloc[1]["goal_id"] and v.state.nav["step"] == 0
        assert v.state.nav["agent"][:2] == (float(sub.iloc[1]["start_x"]), float(sub.iloc[1]["start_z"]))
    finally:
        v.stop()
