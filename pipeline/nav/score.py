"""Navigation scoring (the only place that reads ground truth): view points, success, SPL, failure type.

View points of an instance: the navigable cells (true navigability for the base radius) whose
centre lies within ``view_radius_m`` (1.0 m) of the instance's footprint (its box on the ground
plane) and from which the instance is visible: at least one of ``view_samples`` rays from the
camera (the cell centre at camera height) to points of its box (the centre and the 8 corners
shrunk halfway to the centre) hits that instance first. An instance that no such cell sees (fully
enclosed) falls back to the navigable cells within the radius; the count of such instances is
reported.

Three success rules, side by side (``STOP`` = the agent ended the subtask itself within the step
budget, ``stopped`` in ``subtasks.parquet``; a subtask that spent the budget is a *forced stop*):

* ``success`` (primary, LagMemo's rule): STOP and the stop position within ``success_m`` (1.0 m) of
  the **footprint** of a target instance (its box on the ground plane), measured as the
  footprint distance below;
* ``success_strict`` (GOAT-Bench): STOP within ``success_strict_m`` (0.25 m) geodesic of the
  nearest view point of a target instance;
* ``success_lenient`` (the earlier rule, kept so the change can be read): the final position, forced
  stops included, within ``success_lenient_m`` (1.0 m) geodesic of the nearest view point; as a
  view point may lie 1.0 m from the footprint, this accepts stops up to about 2 m from the object.

Footprint distance. The footprint itself is not navigable (the object stands on it, or on the
table it stands on), so a geodesic to it has to leave the navigable cells for its last stretch.
Here it is the shortest navigable path to a cell from which the object is in sight, plus that
cell's straight-line (Euclidean, ground-plane) offset to the footprint::

    d_F(p) = min over source cells s of  g(p, s) + e(s)

with g the geodesic distance over the navigable cells (as for view points), e(s) the ground-plane
distance from the centre of s to the footprint rectangle (0 inside it), and the sources the
instance's view points (navigable cells within ``view_radius_m`` of the footprint that see the
instance; for an instance no cell sees, the navigable cells within that radius). Visibility keeps
the straight last stretch from passing through a wall: a cell 0.3 m behind the wall the object
stands against is no source, and its d_F is the walk around the wall plus the offset from a
source. At a source p itself d_F(p) = e(p) (g is not shorter than the straight line, up to the
fast-marching error), so a stop next to the object counts by its distance to the footprint. Over
several target instances, the minimum. With ``success_m <= success_lenient_m`` the primary rule is
never looser than the lenient one (up to the fast-marching error): d_F(p) is at least the geodesic
from p to the nearest view point.

d_F is computed per stop: one geodesic field from the stop cell (the geodesic is symmetric), then
the minimum over the sources with their exact offsets. Fast marching measures from the stop cell's
edges, as the view-point distances do from the view points' edges, so d_F may fall short of the
exact value by about half a cell (3 cm).

d0 = geodesic distance from the subtask's start to the nearest view point; SPL = S x d0 /
max(d0, path) with S the primary success and path the metres actually driven.

Failure type of a missed subtask (first rule that applies):

1. ``memory_indexing``: the method has candidates (not ``frontier``) and none lies within
   ``indexing_m`` (1.5 m, ground plane) of a target's footprint;
2. ``verification``: the verifier accepted something farther than ``indexing_m`` from every target
   (``lagmemo_noverify``: the candidate it stopped at), or a correct candidate was scanned and rejected;
3. ``navigation``: otherwise (a right goal never reached or stopped short, or the step limit
   spent: a forced stop is a navigation failure unless rule 1 or 2 applies).

The failure type is that of a primary miss; a subtask that only the lenient rule counts has one too.
"""

from __future__ import annotations

import numpy as np
import pandas as pd


def box_points(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """[9, 3]: the box centre and its corners shrunk halfway to the centre."""
    c = (lo + hi) / 2
    h = (hi - lo) / 4
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    return np.concatenate([c[None], c + corners * h])


def footprint_distance(x: np.ndarray, z: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Ground-plane distance (m) from points (x, z) to the box footprint [lo, hi] (0 inside)."""
    dx = np.maximum(np.maximum(lo[0] - x, 0), x - hi[0])
    dz = np.maximum(np.maximum(lo[2] - z, 0), z - hi[2])
    return np.hypot(dx, dz)


def view_points(sim, lo: np.ndarray, hi: np.ndarray, instance_id: int, radius_m: float,
                n_samples: int = 9) -> tuple[np.ndarray, bool]:
    """([Gz, Gx] bool view-point cells of one instance, whether the visibility fallback was used)."""
    g = sim.grid
    sl = g.rect_slices(lo[0] - radius_m, lo[2] - radius_m, hi[0] + radius_m, hi[2] + radius_m)
    near = np.zeros(g.shape, bool)
    rr, cc = np.mgrid[sl]
    x, z = g.to_world(rr, cc)
    near[sl] = (footprint_distance(x, z, lo, hi) <= radius_m) & sim.navigable[sl]
    cells = np.argwhere(near)
    pts = box_points(np.asarray(lo, float), np.asarray(hi, float))[: max(int(n_samples), 1)]
    vis = sim.visible_from(cells, pts, int(instance_id))
    out = np.zeros(g.shape, bool)
    if vis.any():
        out[cells[vis, 0], cells[vis, 1]] = True
        return out, False
    return near, True


def footprint_sources(sim, targets: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """(source cells [S, 2] (row, col), offsets e [S] metres) of a goal for :func:`footprint_distance_at`.

    ``targets``: [(source cells [Gz, Gx] bool, lo [3], hi [3])] per target instance (its view points and
    box); a cell that is a source of several instances keeps its smallest offset."""
    g = sim.grid
    off = np.full(g.shape, np.inf)                              # [Gz, Gx]
    for src, lo, hi in targets:
        rr, cc = np.nonzero(src)
        x, z = g.to_world(rr, cc)
        off[rr, cc] = np.minimum(off[rr, cc], footprint_distance(x, z, np.asarray(lo, float), np.asarray(hi, float)))
    cells = np.argwhere(np.isfinite(off))
    return cells, off[cells[:, 0], cells[:, 1]]


def footprint_distance_at(sim, sources: tuple[np.ndarray, np.ndarray], x: float, z: float) -> float:
    """Footprint distance d_F (metres, module doc) of the position (x, z): one geodesic field from its cell,
    then min over the sources of g + e (exact offsets); inf when no source is reachable or (x, z) lies off
    the grid. ``sources`` from :func:`footprint_sources`; ``sim`` provides ``grid`` and ``geodesic``."""
    cells, off = sources
    r, c = sim.grid.to_cell(x, z)
    if not len(cells) or not sim.grid.inside(r, c):
        return float("inf")
    at = np.zeros(sim.grid.shape, bool)
    at[r, c] = True
    g = sim.geodesic(at)                                        # [Gz, Gx] (symmetric: from p = to p)
    return float(np.min(g[cells[:, 0], cells[:, 1]] + off))


def spl(success: np.ndarray, d0: np.ndarray, path: np.ndarray) -> np.ndarray:
    """S x d0 / max(d0, path) per subtask (0 where S = 0; 1 for a success with d0 = path = 0)."""
    s = np.asarray(success, float)
    d0, path = np.asarray(d0, float), np.asarray(path, float)
    den = np.maximum(d0, path)
    ratio = np.where(den > 0, d0 / np.where(den > 0, den, 1.0), 1.0)
    return np.where(s > 0, s * ratio, 0.0)


class ViewPointCache:
    """View points per instance id (computed once per house)."""

    def __init__(self, sim, boxes: dict, radius_m: float, n_samples: int):
        self.sim, self.boxes, self.radius_m, self.n = sim, boxes, radius_m, n_samples
        self._vp: dict[int, np.ndarray] = {}
        self.fallback: set[int] = set()

    def get(self, iid: int) -> np.ndarray:
        if iid not in self._vp:
            lo, hi = self.boxes[iid]
            vp, fb = view_points(self.sim, lo, hi, iid, self.radius_m, self.n)
            self._vp[iid] = vp
            if fb:
                self.fallback.add(iid)
        return self._vp[iid]


def failure_type(row, targets: list[tuple[np.ndarray, np.ndarray]], has_candidates: bool, indexing_m: float) -> str:
    """The failure type of a missed subtask (module doc); ``targets`` = [(lo [3], hi [3])] boxes."""
    def near(x, z):
        return any(float(footprint_distance(np.float64(x), np.float64(z), lo, hi)) <= indexing_m for lo, hi in targets)

    cands = [c for c in row["candidates"]]
    correct = [k + 1 for k, c in enumerate(cands) if near(c[0], c[2])]
    if has_candidates and not correct:
        return "memory_indexing"
    acc = list(row["accepted_xz"]) if row["accepted_xz"] is not None else []
    if len(acc) == 2 and not near(acc[0], acc[1]):       # accepted (or, without a verifier, stopped at) a wrong place
        return "verification"
    if set(correct) & set(int(r) for r in row["rejected"]):
        return "verification"
    return "navigation"


#: the columns :func:`score_subtasks` adds to the subtasks table (d_stop: to the nearest view point)
SCORE_COLUMNS = ["d0", "d_stop", "d_stop_footprint", "success", "success_strict", "success_lenient", "failure"]


def judge(stopped: bool, d_footprint: float, d_view: float, cfg) -> dict:
    """The three rules of the module doc for one stop: {success, success_strict, success_lenient}."""
    stopped = bool(stopped)
    return {"success": stopped and d_footprint <= float(cfg.success_m),
            "success_strict": stopped and d_view <= float(cfg.success_strict_m),
            "success_lenient": d_view <= float(cfg.success_lenient_m)}


def score_subtasks(subtasks: pd.DataFrame, goals: pd.DataFrame, sim, boxes: dict, methods_cfg, cfg) -> tuple[pd.DataFrame, dict]:
    """Per subtask: d0, d_stop (view points), d_stop_footprint, the three success rules, spl (primary),
    failure type (of a primary miss). ``boxes[instance_id] = (lo [3], hi [3])``. Returns (table, info)."""
    cache = ViewPointCache(sim, boxes, float(cfg.view_radius_m), int(cfg.view_samples))
    g = goals.set_index("goal_id")
    fields: dict[str, tuple[np.ndarray, tuple]] = {}
    stops: dict[tuple, float] = {}                              # (goal, stop cell) -> d_F
    out = []
    for _, r in subtasks.iterrows():
        gid = r["goal_id"]
        if gid not in fields:
            vp = np.zeros(sim.grid.shape, bool)
            per_inst = []
            for iid in g.loc[gid, "instance_ids"]:
                v = cache.get(int(iid))
                vp |= v
                per_inst.append((v, *boxes[int(iid)]))
            fields[gid] = (sim.geodesic(vp), footprint_sources(sim, per_inst))
        D, src = fields[gid]

        def at(x, z):
            rr, cc = sim.grid.to_cell(x, z)
            return float(D[rr, cc]) if sim.grid.inside(rr, cc) else np.inf

        d0, ds = at(r["start_x"], r["start_z"]), at(r["stop_x"], r["stop_z"])
        key = (gid, *(int(v) for v in sim.grid.to_cell(r["stop_x"], r["stop_z"])))
        if key not in stops:
            stops[key] = footprint_distance_at(sim, src, float(r["stop_x"]), float(r["stop_z"]))
        df = stops[key]
        rules = judge(r["stopped"], df, ds, cfg)
        targets = [boxes[int(i)] for i in g.loc[gid, "instance_ids"]]
        has_c = str(methods_cfg[r["method"]].candidates) != "none" if r["method"] in methods_cfg else True
        ft = "" if rules["success"] else failure_type(r, targets, has_c, float(cfg.indexing_m))
        out.append({"d0": d0, "d_stop": ds, "d_stop_footprint": df, **rules, "failure": ft})
    res = pd.concat([subtasks.reset_index(drop=True), pd.DataFrame(out, columns=SCORE_COLUMNS)], axis=1)
    res["spl"] = spl(res["success"].to_numpy(), np.where(np.isfinite(res["d0"]), res["d0"], 0.0), res["path_m"].to_numpy()) \
        if len(res) else []
    return res, {"view_point_fallback": sorted(cache.fallback)}


def aggregate(per: pd.DataFrame, methods: list[str]) -> pd.DataFrame:
    """SR under the three rules (sr primary, sr_strict, sr_lenient), SPL, the share of subtasks ended by STOP
    (percent) and mean steps per method and modality, plus ``average`` (all subtasks)."""
    rows = []
    for m in methods:
        pm = per[per["method"] == m]
        for mod in ("object", "text", "image", "average"):
            p = pm if mod == "average" else pm[pm["modality"] == mod]
            n = len(p)
            rows.append({"method": m, "modality": mod, "n": n,
                         "sr": 100 * float(p["success"].mean()) if n else np.nan,
                         "sr_strict": 100 * float(p["success_strict"].mean()) if n else np.nan,
                         "sr_lenient": 100 * float(p["success_lenient"].mean()) if n else np.nan,
                         "stopped": 100 * float(p["stopped"].mean()) if n else np.nan,
                         "spl": 100 * float(p["spl"].mean()) if n else np.nan,
                         "mean_steps": float(p["steps"].mean()) if n else np.nan})
    return pd.DataFrame(rows)


def failure_table(per: pd.DataFrame, methods: list[str]) -> pd.DataFrame:
    """Failure counts and shares (percent of all subtasks) per method and type."""
    rows = []
    for m in methods:
        pm = per[per["method"] == m]
        for t in ("memory_indexing", "verification", "navigation"):
            k = int((pm["failure"] == t).sum())
            rows.append({"method": m, "failure": t, "count": k, "percent": 100 * k / max(len(pm), 1)})
    return pd.DataFrame(rows)
