"""Navigation scoring (the only place that reads ground truth): view points, success, SPL, failure type.

View points of an instance: the navigable cells (true navigability for the base radius) whose
centre lies within ``view_radius_m`` (1.0 m) of the instance's footprint (its box on the ground
plane) and from which the instance is visible: at least one of ``view_samples`` rays from the
camera (the cell centre at camera height) to points of its box (the centre and the 8 corners
shrunk halfway to the centre) hits that instance first. An instance that no such cell sees (fully
enclosed) falls back to the navigable cells within the radius; the count of such instances is
reported.

A subtask succeeds when the agent stops within ``success_m`` (1.0 m, LagMemo) geodesic distance of
the nearest view point of any target instance; ``success_strict`` uses ``success_strict_m``
(GOAT-Bench's 0.25 m). d0 = geodesic distance from the subtask's start to the nearest view point;
SPL = S x d0 / max(d0, path), path = metres actually driven.

Failure type of a missed subtask (first rule that applies):

1. ``memory_indexing``: the method has candidates (not ``frontier``) and none lies within
   ``indexing_m`` (1.5 m, ground plane) of a target's footprint;
2. ``verification``: the verifier accepted something farther than ``indexing_m`` from every target
   (``lagmemo_noverify``: the candidate it stopped at), or a correct candidate was scanned and rejected;
3. ``navigation``: otherwise (a right goal never reached or stopped short, or the step limit).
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


def score_subtasks(subtasks: pd.DataFrame, goals: pd.DataFrame, sim, boxes: dict, methods_cfg, cfg) -> tuple[pd.DataFrame, dict]:
    """Per subtask: success (1.0 m), success_strict (0.25 m), spl, d0, d_stop, failure type.
    ``boxes[instance_id] = (lo [3], hi [3])``. Returns (table, info)."""
    cache = ViewPointCache(sim, boxes, float(cfg.view_radius_m), int(cfg.view_samples))
    g = goals.set_index("goal_id")
    fields: dict[str, np.ndarray] = {}
    out = []
    for _, r in subtasks.iterrows():
        gid = r["goal_id"]
        if gid not in fields:
            vp = np.zeros(sim.grid.shape, bool)
            for iid in g.loc[gid, "instance_ids"]:
                vp |= cache.get(int(iid))
            fields[gid] = sim.geodesic(vp)
        D = fields[gid]

        def at(x, z):
            rr, cc = sim.grid.to_cell(x, z)
            return float(D[rr, cc]) if sim.grid.inside(rr, cc) else np.inf

        d0, ds = at(r["start_x"], r["start_z"]), at(r["stop_x"], r["stop_z"])
        s = ds <= float(cfg.success_m)
        targets = [boxes[int(i)] for i in g.loc[gid, "instance_ids"]]
        has_c = str(methods_cfg[r["method"]].candidates) != "none" if r["method"] in methods_cfg else True
        ft = "" if s else failure_type(r, targets, has_c, float(cfg.indexing_m))
        out.append({"d0": d0, "d_stop": ds, "success": bool(s), "success_strict": bool(ds <= float(cfg.success_strict_m)),
                    "failure": ft})
    res = pd.concat([subtasks.reset_index(drop=True), pd.DataFrame(out, columns=["d0", "d_stop", "success", "success_strict", "failure"])], axis=1)
    res["spl"] = spl(res["success"].to_numpy(), np.where(np.isfinite(res["d0"]), res["d0"], 0.0), res["path_m"].to_numpy()) \
        if len(res) else []
    return res, {"view_point_fallback": sorted(cache.fallback)}


def aggregate(per: pd.DataFrame, methods: list[str]) -> pd.DataFrame:
    """SR / SR(0.25 m) / SPL (percent) and mean steps per method and modality, plus ``average`` (all subtasks)."""
    rows = []
    for m in methods:
        pm = per[per["method"] == m]
        for mod in ("object", "text", "image", "average"):
            p = pm if mod == "average" else pm[pm["modality"] == mod]
            n = len(p)
            rows.append({"method": m, "modality": mod, "n": n,
                         "sr": 100 * float(p["success"].mean()) if n else np.nan,
                         "sr_strict": 100 * float(p["success_strict"].mean()) if n else np.nan,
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
