"""Preview pictures: masks overlaid on the frame, each named by its nearest catalogue category."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pipeline.perception.masks import mask_stats


def palette(n: int, seed: int = 0) -> np.ndarray:
    """[n, 3] uint8 distinct-ish colours (golden-ratio hues), fixed for a given n."""
    h = (np.arange(n) * 0.618033988749895 + 0.1 * seed) % 1.0
    hsv = np.stack([h * 179, np.full(n, 200), np.full(n, 255)], -1).astype(np.uint8)[None]
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0]


def nearest_names(features: np.ndarray, text_emb: np.ndarray, names: list[str]) -> list[str]:
    """Name of the most cosine-similar catalogue entry per feature row."""
    if len(features) == 0 or len(names) == 0:
        return []
    return [names[i] for i in np.argmax(features @ text_emb.T, axis=1)]


def render_preview(rgb: np.ndarray, labels: np.ndarray, names: list[str], scale: int = 4,
                   alpha: float = 0.5, min_label_px: int = 30) -> np.ndarray:
    """[H*scale, W*scale, 3] uint8 RGB: colour-coded masks, outlines, and a name on each mask of
    at least ``min_label_px`` pixels (at its bbox centre)."""
    H, W = labels.shape
    m = int(labels.max()) + 1 if labels.size else 0
    img = rgb.astype(np.float32)
    if m > 0:
        pal = palette(m).astype(np.float32)
        on = labels >= 0
        img[on] = (1 - alpha) * img[on] + alpha * pal[labels[on]]
    big = cv2.resize(img.clip(0, 255).astype(np.uint8), (W * scale, H * scale), interpolation=cv2.INTER_NEAREST)
    labs = cv2.resize(labels.astype(np.int32), (W * scale, H * scale), interpolation=cv2.INTER_NEAREST)
    edge = np.zeros(labs.shape, bool)
    edge[:, 1:] |= labs[:, 1:] != labs[:, :-1]
    edge[1:] |= labs[1:] != labs[:-1]
    big[edge] = 255
    area, bbox = mask_stats(labels)
    for k in range(min(m, len(names))):
        if area[k] < min_label_px:
            continue
        x0, y0, x1, y1 = bbox[k]
        cx, cy = int((x0 + x1) / 2 * scale), int((y0 + y1) / 2 * scale)
        text = f"{k}:{names[k]}"
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
        org = (max(0, min(cx - tw // 2, W * scale - tw)), max(th, cy))
        cv2.putText(big, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(big, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return big


def write_png(path: str | Path, rgb: np.ndarray) -> None:
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path}")
