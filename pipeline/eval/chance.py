"""Chance baselines of goal localisation: what k points succeed on without any memory, and a floor-plan prior.

The chance rows use only the house's navigable map (explore ``map.zarr``: navigable [Gz, Gx] bool, attrs
``origin_xz`` = world (x, z) of cell [0, 0]'s centre, ``cell_m``; rows follow world z, columns x) and
the success rule of :mod:`pipeline.eval.metrics` (ground-plane distance to the nearest ground-truth
position within ``radius_m``):

* ``chance-random``: k navigable points drawn uniformly (with replacement). Its per-goal success is
  the exact probability ``1 - (1 - p)^k``, p = share of navigable cells within the radius of the
  goal, so no sampling noise enters the comparison.
* ``chance-layout``: one fixed, goal-independent layout of k points per house, computed from the
  navigable map alone (k-means of the navigable cell centres: the k points that cover the floor best
  in the mean-squared sense). No goal is looked at, so it is legitimate on test houses.
* ``room-prior`` ("room prior (reads the floor plan)", :data:`LABELS`): k uniform navigable points
  inside the rooms of the type the query names ("... in the kitchen"), when it names one
  (:func:`room_type_named`; the longest room-type word found wins), otherwise anywhere (=
  ``chance-random``; image goals always: their label is not read). It is **not chance**: it reads the
  house's true room layout (the explore map's ``rooms`` attrs: type and rectangle), ground truth no
  method is given, so the evaluation flags it (:data:`READS_GROUND_TRUTH`) as it flags ``perception=sim``.
  Exact probability as for ``chance-random``.
"""

from __future__ import annotations

import numpy as np

from pipeline.world.catalogue import ROOM_TYPES

CHANCE_METHODS = ("chance-random", "chance-layout")     # chance rows: the navigable map only
PRIOR_METHODS = ("room-prior",)                         # reads ground truth (the floor plan)
BASELINE_METHODS = (*CHANCE_METHODS, *PRIOR_METHODS)    # the rows `make evaluate` adds beside the methods
LABELS = {"room-prior": "room prior (reads the floor plan)"}
READS_GROUND_TRUTH = {"room-prior": "the house's true room rectangles and room types"}


def label(method: str) -> str:
    """The name a report shows for ``method``, with "[reads ground truth]" for :data:`READS_GROUND_TRUTH` rows."""
    name = LABELS.get(method, method)
    return f"{name} [reads ground truth]" if method in READS_GROUND_TRUTH else name


def navigable_xz(navigable: np.ndarray, origin_xz, cell_m: float) -> np.ndarray:
    """World (x, z) metres of every navigable cell centre, [C, 2]."""
    iz, ix = np.nonzero(np.asarray(navigable, bool))
    return np.stack([origin_xz[0] + ix * float(cell_m), origin_xz[1] + iz * float(cell_m)], 1).astype(np.float64)


def random_points_success(cells_xz: np.ndarray, gt: np.ndarray, radius_m: float, k: int) -> float:
    """P(at least one of k uniform navigable points lies within ``radius_m`` of a ground-truth position).

    ``cells_xz`` [C, 2] navigable cell centres; ``gt`` [M, 3] world positions (y ignored)."""
    if len(cells_xz) == 0:
        return 0.0
    g = np.asarray(gt, np.float64).reshape(-1, 3)[:, [0, 2]]                       # [M, 2]
    d2 = ((cells_xz[:, None, :] - g[None]) ** 2).sum(-1).min(1)                   # [C]
    p = float((d2 <= radius_m ** 2).mean())
    return 1.0 - (1.0 - p) ** int(k)


def coverage_layout(cells_xz: np.ndarray, k: int, iters: int = 50) -> np.ndarray:
    """k points [k', 2] (k' = min(k, C)) covering the navigable cells: Lloyd's k-means, deterministic
    farthest-point initialisation starting from the cell nearest the centroid."""
    c = np.asarray(cells_xz, np.float64)
    if len(c) == 0:
        return np.zeros((0, 2))
    k = min(int(k), len(c))
    first = int(np.argmin(((c - c.mean(0)) ** 2).sum(1)))
    centres = [c[first]]
    d2 = ((c - c[first]) ** 2).sum(1)
    for _ in range(1, k):
        j = int(np.argmax(d2))
        centres.append(c[j])
        d2 = np.minimum(d2, ((c - c[j]) ** 2).sum(1))
    centres = np.stack(centres)                                                      # [k, 2]
    for _ in range(int(iters)):
        a = ((c[:, None, :] - centres[None]) ** 2).sum(-1).argmin(1)                 # [C]
        new = np.stack([c[a == j].mean(0) if (a == j).any() else centres[j] for j in range(k)])
        if np.allclose(new, centres):
            break
        centres = new
    return centres


def layout_success(layout_xz: np.ndarray, gt: np.ndarray, radius_m: float) -> bool:
    """Whether any layout point [k, 2] lies within ``radius_m`` of a ground-truth position [M, 3] (x, z)."""
    if len(layout_xz) == 0:
        return False
    g = np.asarray(gt, np.float64).reshape(-1, 3)[:, [0, 2]]
    d2 = ((np.asarray(layout_xz)[:, None, :] - g[None]) ** 2).sum(-1)
    return bool((d2 <= radius_m ** 2).any())


def room_type_named(query: str, room_types=ROOM_TYPES) -> str:
    """The room type a query names ("" when none): the longest of ``room_types`` found as whole words."""
    import re

    q = " ".join(str(query).lower().split())
    found = [t for t in room_types if re.search(rf"\b{re.escape(t)}\b", q)]
    return max(found, key=len) if found else ""


def cells_in_rooms(cells_xz: np.ndarray, rooms, room_type: str) -> np.ndarray:
    """The navigable cells [C', 2] inside the rectangles of every room of ``room_type``
    (``rooms``: [{type, rect_xz: [x0, z0, x1, z1]}], the explore map attrs)."""
    inside = np.zeros(len(cells_xz), bool)
    for r in rooms or []:
        if str(r.get("type", "")) == room_type:
            x0, z0, x1, z1 = (float(v) for v in r["rect_xz"])
            inside |= ((cells_xz[:, 0] >= min(x0, x1)) & (cells_xz[:, 0] <= max(x0, x1))
                       & (cells_xz[:, 1] >= min(z0, z1)) & (cells_xz[:, 1] <= max(z0, z1)))
    return cells_xz[inside]


def chance_per_goal(goals, navigable: np.ndarray, origin_xz, cell_m: float, radius_m: float, k: int,
                    layout_iters: int = 50, rooms=None) -> list[dict]:
    """Rows {method, goal_id, modality, success} of the chance baselines for every scorable goal
    (``goals``: DataFrame with goal_id, modality, query, positions, scorable). ``success`` is a
    probability for ``chance-random`` / ``room-prior`` and 0/1 for ``chance-layout``. ``rooms``
    (the explore map's room list) enables ``room-prior``."""
    cells = navigable_xz(navigable, origin_xz, cell_m)
    layout = coverage_layout(cells, k, layout_iters)
    g = goals[goals["scorable"].astype(bool)] if "scorable" in goals else goals
    rows = []
    for _, goal in g.iterrows():
        gt = np.asarray([np.asarray(p, np.float64) for p in goal["positions"]]).reshape(-1, 3)
        rows.append({"method": "chance-random", "goal_id": goal["goal_id"], "modality": goal["modality"],
                     "success": random_points_success(cells, gt, radius_m, k)})
        rows.append({"method": "chance-layout", "goal_id": goal["goal_id"], "modality": goal["modality"],
                     "success": float(layout_success(layout, gt, radius_m))})
        if rooms is not None:
            rt = room_type_named(goal.get("query", "")) if goal["modality"] != "image" else ""
            rc = cells_in_rooms(cells, rooms, rt) if rt else cells
            rows.append({"method": "room-prior", "goal_id": goal["goal_id"], "modality": goal["modality"],
                         "success": random_points_success(rc if len(rc) else cells, gt, radius_m, k)})
    return rows
