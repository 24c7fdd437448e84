"""Hand-made RGB-D frames with known instances, for perception tests.

A room seen head-on: wall (id 0, 3 m away) above a planar floor (id 1, camera
0.88 m above it, meeting the wall at 3 m), and axis-aligned boxes in front of the wall, each a flat
colour at its own depth. Everything is exact, so masks are known by construction.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

CATEGORIES = {0: ("wall", "white painted", True), 1: ("floor", "wooden", True),
              2: ("sofa", "blue leather", False), 3: ("chair", "red wooden", False),
              4: ("lamp", "yellow metal", False), 5: ("chair", "green plastic", False)}
COLOURS = {0: (200, 200, 190), 1: (120, 80, 40), 2: (30, 60, 200), 3: (200, 30, 30),
           4: (230, 220, 40), 5: (40, 180, 60)}


def frame(h: int = 60, w: int = 80, boxes=None):
    """-> rgb [h,w,3] u8, depth [h,w] f32 metres, instance [h,w] i32.

    ``boxes``: list of (instance_id, y0, y1, x0, x1, depth_m); default: a sofa, two chairs, a lamp.
    """
    if boxes is None:
        boxes = [(2, int(.45 * h), int(.8 * h), int(.1 * w), int(.45 * w), 2.0),
                 (3, int(.5 * h), int(.85 * h), int(.55 * w), int(.7 * w), 1.5),
                 (5, int(.55 * h), int(.9 * h), int(.75 * w), int(.92 * w), 1.2),
                 (4, int(.2 * h), int(.5 * h), int(.5 * w), int(.54 * w), 2.5)]
    f = (w / 2.0) / np.tan(np.deg2rad(79.0) / 2.0)       # the classical segmenter's default hfov
    cy = (h - 1) / 2.0
    horizon = int(np.ceil(cy + f * 0.88 / 3.0))          # first row where the floor is nearer than the wall
    inst = np.zeros((h, w), np.int32)
    inst[horizon:] = 1
    depth = np.full((h, w), 3.0, np.float32)
    v = np.arange(horizon, h, dtype=np.float64)
    depth[horizon:] = (f * 0.88 / (v - cy))[:, None]     # planar floor, camera 0.88 m above it
    for iid, y0, y1, x0, x1, d in boxes:
        inst[y0:y1, x0:x1] = iid
        depth[y0:y1, x0:x1] = d
    rgb = np.zeros((h, w, 3), np.uint8)
    for iid, col in COLOURS.items():
        rgb[inst == iid] = col
    return rgb, depth, inst


def instances() -> pd.DataFrame:
    ids = sorted(CATEGORIES)
    return pd.DataFrame({
        "instance_id": np.array(ids, np.int32),
        "category": [CATEGORIES[i][0] for i in ids],
        "room": ["living room"] * len(ids),
        "attributes": [CATEGORIES[i][1] for i in ids],
        "is_structure": [CATEGORIES[i][2] for i in ids],
    })
