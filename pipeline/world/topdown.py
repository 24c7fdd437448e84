"""Top-down pictures of a house map (floor plan, explored area, path)."""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.world.geometry import Grid

ROOM_TINTS = np.array([[230, 214, 190], [198, 222, 236], [214, 236, 198], [236, 204, 214], [224, 214, 240],
                       [240, 232, 190], [200, 232, 224], [232, 220, 204], [210, 210, 236], [236, 226, 226]],
                      np.uint8)


def topdown_image(grid: Grid, room_map: np.ndarray, occupied: np.ndarray, explored: np.ndarray | None = None,
                  path_xz: np.ndarray | None = None, px_per_cell: int = 2) -> np.ndarray:
    """RGB uint8 picture [Gz * s, Gx * s, 3]: rooms tinted, obstacles dark, unexplored floor hatched grey,
    path in red (start green, end blue). Row 0 is world z = origin_z (north up = -z is at the top)."""
    img = np.full(room_map.shape + (3,), 255, np.uint8)
    inside = room_map >= 0
    img[inside] = ROOM_TINTS[room_map[inside] % len(ROOM_TINTS)]
    if explored is not None:
        unseen = inside & ~explored
        img[unseen] = (img[unseen] * 0.55).astype(np.uint8)
    img[occupied] = (60, 60, 64)
    s = int(px_per_cell)
    img = np.repeat(np.repeat(img, s, axis=0), s, axis=1)
    if path_xz is not None and len(path_xz):
        cols = (np.asarray(path_xz)[:, 0] - grid.origin_x) / grid.cell_m * s + s / 2
        rows = (np.asarray(path_xz)[:, 1] - grid.origin_z) / grid.cell_m * s + s / 2
        pts = np.stack([cols, rows], 1).round().astype(np.int32)
        cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, (220, 30, 30), 1, cv2.LINE_AA)
        cv2.circle(img, tuple(int(v) for v in pts[0]), 4, (20, 170, 20), -1)
        cv2.circle(img, tuple(int(v) for v in pts[-1]), 4, (30, 60, 220), -1)
    return img


def write_png(path, rgb: np.ndarray) -> None:
    cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1]))
