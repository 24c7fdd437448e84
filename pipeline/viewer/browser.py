"""Headless Chromium (the system's, driven by Playwright) for the viewer's tests, screenshots and benchmark.

No browser is downloaded: Playwright launches ``/usr/bin/chromium`` (Debian's ``chromium``
package, installed by ``make install`` as root). WebGL runs on SwiftShader (software GL).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from pipeline.errors import UserError

CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser")
FLAGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--use-gl=angle", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage"]


def chromium_path() -> str | None:
    """The system Chromium (``LAGMEMO_CHROMIUM`` overrides), or None when absent."""
    env = os.environ.get("LAGMEMO_CHROMIUM")
    for p in ([env] if env else []) + list(CHROMIUM_CANDIDATES):
        if p and Path(p).is_file() and os.access(p, os.X_OK):
            return p
    return None


@contextmanager
def browser_page(width: int = 1280, height: int = 800):
    """A fresh headless Chromium (own temporary profile) and one page of ``width`` x ``height`` CSS px."""
    from playwright.sync_api import sync_playwright

    exe = chromium_path()
    if exe is None:
        raise UserError("no system Chromium at /usr/bin/chromium; install it with `apt-get install -y chromium` "
                        "(make install does it as root)")
    profile = tempfile.mkdtemp(prefix="lagmemo-chromium-")
    try:
        with sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                profile, executable_path=exe, headless=True, args=FLAGS, ignore_default_args=["--headless"],
                viewport={"width": width, "height": height})
            try:
                page = ctx.pages[0] if ctx.pages else ctx.new_page()
                yield page
            finally:
                ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)


def screenshot(page) -> np.ndarray:
    """[H, W, 3] u8 RGB of the page as drawn now."""
    import cv2

    png = page.screenshot(type="png")
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    return img[..., ::-1].copy()


def canvas_box(page) -> dict:
    """Bounding box (x, y, width, height in CSS px) of the largest canvas on the page (the WebGL view)."""
    boxes = [c.bounding_box() for c in page.locator("canvas").all()]
    boxes = [b for b in boxes if b]
    if not boxes:
        raise RuntimeError("no canvas on the page")
    return max(boxes, key=lambda b: b["width"] * b["height"])


def distinct_colours(img: np.ndarray, quant: int = 8) -> int:
    """Number of distinct colours of ``img`` [H, W, 3] u8 after quantising each channel to ``256 / quant`` levels."""
    q = (np.asarray(img) // quant).astype(np.int32).reshape(-1, 3)
    return int(len(np.unique(q[:, 0] * 65536 + q[:, 1] * 256 + q[:, 2])))


def canvas_crop(page, img: np.ndarray) -> np.ndarray:
    b = canvas_box(page)
    s = img.shape[1] / page.viewport_size["width"]
    x0, y0 = int(b["x"] * s), int(b["y"] * s)
    return img[y0:y0 + int(b["height"] * s), x0:x0 + int(b["width"] * s)]


def changed_fraction(a: np.ndarray, b: np.ndarray, tol: int = 24) -> float:
    """Fraction of pixels whose RGB differs by more than ``tol`` (sum of channel differences)."""
    if a.shape != b.shape:
        return 1.0
    return float((np.abs(a.astype(np.int16) - b.astype(np.int16)).sum(-1) > tol).mean())


def open_viewer_page(page, url: str, timeout_s: float = 90.0, min_colours: int = 200,
                     settle: float = 0.01) -> tuple[np.ndarray, float]:
    """Load ``url``, wait for the WebGL canvas and for the splats to be drawn and settled: at least
    ``min_colours`` distinct colours inside the canvas and two consecutive screenshots differing in
    under ``settle`` of their pixels. Returns (screenshot, seconds from navigation to that frame)."""
    t0 = time.perf_counter()
    page.goto(url, wait_until="domcontentloaded", timeout=timeout_s * 1e3)
    page.wait_for_selector("canvas", state="visible", timeout=timeout_s * 1e3)
    # viser's "software WebGL" notice would cover part of the view in screenshots
    page.add_style_tag(content=".mantine-Notification-root { display: none !important; }")
    img, prev = None, None
    while time.perf_counter() - t0 < timeout_s:
        img = screenshot(page)
        if distinct_colours(canvas_crop(page, img)) >= min_colours:
            if prev is not None and changed_fraction(prev, img) < settle:
                return img, time.perf_counter() - t0
            prev = img
        page.wait_for_timeout(300)
    n = distinct_colours(canvas_crop(page, img)) if img is not None else 0
    raise TimeoutError(f"viewer at {url}: the canvas showed {n} distinct colours (want >= {min_colours}, settled) "
                       f"after {timeout_s:.0f}s")


def type_query(page, text: str, timeout_s: float = 30.0) -> None:
    """Type ``text`` into the Query panel's text box and press the 'Run text query' button."""
    # viser's label ``for`` does not point at the input's id: find the input in the labelled row
    box = page.locator("xpath=//label[normalize-space()='query']/ancestor::div[contains(@class,'mantine-Flex-root')][1]"
                       "//input").first
    box.click(timeout=timeout_s * 1e3)
    box.fill(text, timeout=timeout_s * 1e3)
    page.get_by_role("button", name="Run text query").click(timeout=timeout_s * 1e3)


def save_png(img: np.ndarray, path: Path) -> Path:
    import cv2

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), np.ascontiguousarray(img[..., ::-1])):
        raise OSError(f"could not write {path}")
    return path


__all__ = ["browser_page", "canvas_box", "changed_fraction", "chromium_path", "distinct_colours", "open_viewer_page", "save_png",
           "screenshot", "type_query"]
