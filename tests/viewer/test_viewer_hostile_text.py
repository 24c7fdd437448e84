"""The viewer in a real headless Chromium over a small hand-made scene (no pipeline run): text typed or
stored by someone else is shown literally and never runs as script, a failing callback is one line in its
panel, and the memory-entry panel opens with the crops' real pixels.

The scene: 400 Gaussians, three memory entries, two goals (one whose category is an HTML injection), two
explore frames whose halves are solid red / green and a gradient, and three perceive masks over them,
written as real artifacts through the store (mask_crops reads them as it reads the pipeline's).
"""

from __future__ import annotations

import os
import time
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from pipeline.errors import UserError
from pipeline.runner import compose
from pipeline.store import Store
from pipeline.viewer.app import Viewer
from pipeline.viewer.browser import browser_page, chromium_path
from pipeline.viewer.data import SceneData
from pipeline.viewer.query import QueryResult
from pipeline.viewer.text import clean, md_text

IFRAME = """sofa <iframe srcdoc="<script>parent.document.title='XSS-FIRED'</script>"></iframe>"""
IMG = """chair <img src=x onerror="document.title='XSS-IMG'">"""
LABEL = """<img src=y onerror="document.title='XSS-LABEL'"> lamp"""
D = 4                                                     # feature width of the hand-made memory
RED, GREEN = (220, 30, 30), (30, 200, 40)


def _feature(i: int) -> np.ndarray:
    f = np.zeros(D, np.float32)
    f[i] = 1.0
    return f


def _artifacts(root) -> dict:
    """explore (frames.zarr rgb) and perceive (masks.parquet, masks.zarr labels) of two 32 x 32 frames."""
    store = Store(root)
    rgb = np.zeros((2, 32, 32, 3), np.uint8)
    rgb[0, :, :16] = RED
    rgb[0, :, 16:] = GREEN
    rgb[1] = np.stack([*np.meshgrid(np.arange(32) * 8, np.arange(32) * 8, indexing="xy"), np.full((32, 32), 90)],
                      -1).astype(np.uint8)
    arts = {}
    for stage, write in (("explore", lambda w: w.write_arrays("frames", {"rgb": rgb})),
                         ("perceive", lambda w: (w.write_arrays("masks", {"labels": np.zeros((2, 32, 32), np.int16)}),
                                                 w.write_table("masks", pa.table({
                                                     "frame": pa.array([0, 0, 1], pa.int32()),
                                                     "bbox": pa.array([[0, 0, 16, 32], [16, 0, 32, 32], [4, 4, 28, 28]],
                                                                      pa.list_(pa.int32())),
                                                     "feature": pa.FixedSizeListArray.from_arrays(
                                                         pa.array(np.stack([_feature(0), _feature(1), _feature(2)]).ravel()),
                                                         D)}))))):
        w = store.begin("hand", stage, "0" * 16)
        write(w)
        arts[stage] = store.commit(w, {"key": "0" * 16, "stage": stage, "version": 1, "end_time": "now"})
    return arts


class FakeEngine:
    """The query engine's surface the viewer uses: methods, a text encoder, text / goal queries."""

    methods = ["lagmemo", "vlmaps"]

    def __init__(self, fail: BaseException | None = None):
        self.fail = fail
        self.encoder = SimpleNamespace(encode_text=lambda texts: np.stack([_feature(i % D) for i in range(len(texts))]))

    def query_text(self, text: str) -> QueryResult:
        if self.fail is not None:
            raise self.fail
        if not text.strip():
            raise UserError("empty query: type some text")
        text.encode("utf-8")                              # what a real text encoder does first
        rows = [{"method": m, "goal_id": "", "rank": r, "x": 0.5 * r, "y": 0.5, "z": 0.5 * k, "score": 1.0 / r}
                for k, m in enumerate(self.methods) for r in range(1, 6)]
        return QueryResult(goal_id="", text=text, modality="text", predictions=pd.DataFrame(rows), per_goal=None,
                           truth=np.zeros((0, 3)), encode_ms=1.0, lookup_ms={}, total_ms=2.0)

    def goal_image(self, goal_id):
        return None


def hand_scene(root) -> SceneData:
    rng = np.random.default_rng(0)
    n = 400
    means = rng.uniform([0, 0, 0], [4, 2, 4], (n, 3)).astype(np.float32)
    entry = np.repeat(np.arange(4), n // 4) - 1                      # entries 0..2, and -1 (none)
    entries = pd.DataFrame({"entry": [0, 1, 2], "coarse": [0, 0, 1], "fine": [0, 1, 0], "n_gaussians": [100] * 3,
                            "occupancy": [3, 2, 2], "x": [1.0, 2.0, 3.0], "y": [0.5] * 3, "z": [1.0, 2.0, 3.0]})
    c2w = np.tile(np.eye(4), (2, 1, 1))
    c2w[1, 0, 3] = 1.0
    goals = pd.DataFrame({"goal_id": ["e0_s00", "e0_s01"], "modality": ["object", "text"],
                          "query": [LABEL, "a red chair"], "category": [LABEL, "chair"]})
    return SceneData(scene="hand", means=means, rgb=rng.uniform(0, 1, (n, 3)).astype(np.float32),
                     radius=np.full(n, 0.05, np.float32), opacity=np.full(n, 0.9, np.float32), entry=entry,
                     coarse=np.clip(entry, -1, 1), c2w=c2w, keyframes=np.array([0, 1]),
                     intrinsics={"fx": 20.0, "fy": 20.0, "cx": 16.0, "cy": 16.0, "width": 32, "height": 32},
                     house=np.full((20, 20), 2, np.uint8), origin_xz=(0.0, 0.0), cell_m=0.2, floor_y=0.0,
                     entries=entries, entry_features=np.stack([_feature(0), _feature(1), _feature(2)]), goals=goals,
                     predictions=pd.DataFrame(), methods=FakeEngine.methods, top_k=5, radius_m=1.0,
                     arts=_artifacts(root))


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    cfg = compose(["scene=tiny", "view.port=0"])
    v = Viewer(cfg, hand_scene(tmp_path_factory.mktemp("hand")), FakeEngine(), None,
               "no navigate artifact; make it with `make navigate SCENE=hand ARGS='<b>x</b>'`")
    v.start()
    yield v
    v.stop()


def test_md_text_is_literal_and_inert():
    for s in (IFRAME, IMG, "![x](/etc/passwd)", "[a](javascript:alert(1))", "**b** _i_ `c` ~~s~~ # h", "a\nb\r\n- c"):
        out = md_text(s)
        assert "<" not in out and ">" not in out and "![" not in out and "](" not in out and "\n" not in out
    assert md_text("1.5 m & 2 > 1") == "1\\.5 m &amp; 2 &gt; 1"
    assert clean("sofa \ud800") == "sofa \\ud800" and md_text("\ud800").encode("utf-8")
    assert clean("a\u202eb\u200dc\td") == "a b c d"                 # bidi override, zero-width joiner, tab


def _need_chromium():
    if chromium_path() is None:
        # as for the other browser tests: `make install` as root installs Debian's chromium
        if os.geteuid() == 0:
            pytest.fail("no system Chromium although `make install` installs it as root: apt-get install -y chromium")
        pytest.skip("no system Chromium: sudo apt-get install -y chromium")


def _open(page, url: str) -> None:
    page.goto(url, wait_until="domcontentloaded", timeout=90_000)
    page.get_by_text("LagMemo viewer: hand").first.wait_for(timeout=90_000)


def _panel_texts(page) -> str:
    return page.evaluate("document.body.innerText")


#: mean RGB of every visible <img> of the given natural size (the mask crops), read through a canvas
_IMG_MEANS = """(px) => Array.from(document.images)
  .filter(im => im.complete && im.naturalWidth === px && im.naturalHeight === px && im.offsetParent !== null)
  .map(im => { const c = document.createElement('canvas'); c.width = c.height = px;
    const g = c.getContext('2d'); g.drawImage(im, 0, 0); const d = g.getImageData(0, 0, px, px).data;
    const s = [0, 0, 0], s2 = [0, 0, 0]; const n = d.length / 4;
    for (let i = 0; i < d.length; i += 4) for (let k = 0; k < 3; k++) { s[k] += d[i + k]; s2[k] += d[i + k] ** 2; }
    return [s.map(v => v / n), s2.map((v, k) => Math.sqrt(Math.max(v / n - (s[k] / n) ** 2, 0)))]; })"""


def _wait(pred, timeout_s: float = 30.0):
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout_s:
        out = pred()
        if out:
            return out
        time.sleep(0.25)
    return pred()


def _no_script_ran(page, dialogs) -> None:
    page.wait_for_timeout(3000)                                     # the script fired within 3 s
    assert "XSS" not in page.title() and not dialogs, page.title()
    assert page.evaluate("document.querySelectorAll('iframe, img[src=\"x\"], img[src=\"y\"], b').length") == 0


def test_injections_are_shown_literally_and_run_no_script(viewer):
    _need_chromium()
    viewer.pick_entry(0)                                            # nearest labels: the hostile goal category
    with browser_page() as page:
        dialogs: list[str] = []
        page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
        _open(page, viewer.url)
        for q in (IFRAME, IMG):                                     # sent to a connected browser
            assert viewer._safe(lambda: viewer.run_query(text=q))   # the "Run text query" button's call
            assert viewer.state.result.text == q
            assert _wait(lambda: q in _panel_texts(page)), _panel_texts(page)   # character for character
            _no_script_ran(page, dialogs)
        text = _panel_texts(page)
        assert LABEL in text                                        # the goal text among the entry's labels
        assert "make navigate SCENE=hand ARGS='<b>x</b>'" in text   # a command line with markup in it
        # typed into the real text box and run with the real button, as a user would
        box = page.locator("xpath=//label[normalize-space()='query']/ancestor::div[contains(@class,'mantine-Flex-root')][1]"
                           "//input").first
        n = viewer.state.n_queries
        box.fill(IFRAME)
        page.get_by_role("button", name="Run text query").click()
        assert _wait(lambda: viewer.state.n_queries > n) and viewer.state.result.text == IFRAME
        assert _wait(lambda: IFRAME in _panel_texts(page))
        _no_script_ran(page, dialogs)
    with browser_page() as page:                                    # a browser that connects afterwards
        dialogs = []
        page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
        _open(page, viewer.url)
        assert _wait(lambda: IFRAME in _panel_texts(page) and LABEL in _panel_texts(page))
        _no_script_ran(page, dialogs)


def test_a_failing_callback_is_one_line_in_its_panel_and_the_server_stays_up(viewer):
    _need_chromium()
    assert viewer._safe(lambda: viewer.run_query(text="sofa \ud800"))   # a lone surrogate: shown escaped
    assert "sofa \\\\ud800" in viewer._result_md.content
    engine = viewer.engine
    try:
        viewer.engine = FakeEngine(fail=UnicodeEncodeError("utf-8", "\ud800", 0, 1, "surrogates not allowed"))
        assert not viewer._safe(lambda: viewer.run_query(text="x"))
        first = viewer._result_md.content
        viewer.engine = FakeEngine(fail=RuntimeError("kaput <b>bold</b>\nsecond line"))
        assert not viewer._safe(lambda: viewer.run_query(text="x"))
        second = viewer._result_md.content
    finally:
        viewer.engine = engine
    assert first.startswith("error: UnicodeEncodeError") and "\n" not in first
    assert second.startswith("error: RuntimeError\\: kaput &lt;b&gt;") and "\n" not in second and "<b>" not in second
    assert not viewer._safe(lambda: viewer.pick_entry(10**6), viewer._entry_md)
    assert "not a kept memory entry" in viewer._entry_md.content
    with browser_page() as page:                                   # a client that connects afterwards
        _open(page, viewer.url)
        text = _wait(lambda: (t := _panel_texts(page)) and "kaput <b>bold</b> second line" in t and t)
        assert "error: RuntimeError: kaput <b>bold</b> second line" in text
        assert "not a kept memory entry" in text
    viewer.pick_entry(0)


def test_entry_panel_opens_with_the_masks_pixels(tmp_path):
    """A fresh viewer: entry 0 is shown as the page opens, its crops are the masks' pixels (red half first),
    not black squares; an entry with fewer crops than thumbnails hides the rest."""
    _need_chromium()
    cfg = compose(["scene=tiny", "view.port=0", "view.n_thumbnails=3", "view.thumbnail_px=48"])
    v = Viewer(cfg, hand_scene(tmp_path), FakeEngine(), None, "no navigate artifact")
    v.start()
    try:
        assert v.state.picked_entry == 0 and len(v.state.crops) == 3
        with browser_page() as page:
            _open(page, v.url)
            stats = _wait(lambda: (s := page.evaluate(_IMG_MEANS, 48)) and len(s) == 3 and s, 60)
            assert stats and len(stats) == 3, stats
            means = np.array([m for m, _ in stats])                   # [3, 3] mean RGB per crop, as drawn
            stds = np.array([s for _, s in stats])
            want = np.array([c.reshape(-1, 3).mean(0) for c in v.state.crops])
            assert np.abs(means - want).max() < 12, (means, want)       # the crops the server made (JPEG)
            # mask 0: the red half of frame 0, a 16 x 32 box scaled into the square's left half (black padding)
            assert np.abs(means[0] - 0.5 * np.array(RED)).max() < 12
            assert np.abs(means[1] - 0.5 * np.array(GREEN)).max() < 12
            assert (means.max(axis=1) > 60).all()                      # no black square
            assert stds[2].max() > 20                                  # the gradient crop is not flat
            text = _panel_texts(page)
            assert "entry 0" in text and "crops: the perceive masks" in text and "frame 0, cos 1.00" in text
    finally:
        v.stop()


def test_an_entry_without_masks_says_so(tmp_path):
    cfg = compose(["scene=tiny", "view.port=0"])
    data = hand_scene(tmp_path)
    empty = Store(tmp_path / "empty").begin("hand", "perceive", "1" * 16)
    empty.write_arrays("masks", {"labels": np.zeros((2, 32, 32), np.int16)})
    empty.write_table("masks", pa.table({"frame": pa.array([], pa.int32()), "bbox": pa.array([], pa.list_(pa.int32())),
                                          "feature": pa.FixedSizeListArray.from_arrays(pa.array([], pa.float32()), D)}))
    data.arts["perceive"] = Store(tmp_path / "empty").commit(empty, {"key": "1" * 16, "stage": "perceive", "version": 1,
                                                                     "end_time": "now"})
    v = Viewer(cfg, data, FakeEngine(), None, "")
    v.start()
    try:
        assert v.state.picked_entry == 0 and v.state.crops == []
        assert "crops: none" in v._entry_md.content and not any(t.visible for t in v._thumbs)
    finally:
        v.stop()
