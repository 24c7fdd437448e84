"""Seeded procedural houses: rooms, doors, walls, furniture, small and wall-mounted objects.

World frame: Habitat's (x right, y up, z backward), metres; the floor is at y = 0 and the
footprint covers x in [0, W], z in [0, D]. Every instance (objects and the per-room floor,
wall and ceiling) gets an integer id; the renderer's instance buffer uses the same ids.

Public API: :func:`generate_house` -> :class:`House` (``instances_table()``, ``navigable(r)``,
``mesh()``, ``grid``, ``rooms``, ``doors``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import ndimage

from pipeline.errors import UserError
from pipeline.world import catalogue as cat
from pipeline.world.config import SceneConfig
from pipeline.world.geometry import Grid, Part, disk, part_mesh

T = cat.TEXTURE_ID
AGENT_HEIGHT_M = 1.5     # parts starting below this height block the agent
GRID_MARGIN_M = 0.5
CELL_M = 0.05


@dataclass
class Room:
    index: int
    type: str
    name: str
    x0: float
    z0: float
    x1: float
    z1: float

    @property
    def area(self) -> float:
        return (self.x1 - self.x0) * (self.z1 - self.z0)

    @property
    def center(self) -> tuple[float, float]:
        return (self.x0 + self.x1) / 2, (self.z0 + self.z1) / 2


@dataclass
class Door:
    x: float          # centre of the opening
    z: float
    along: str        # "x": the wall runs along x (door spans x), "z": the wall runs along z
    rooms: tuple[int, int]
    width: float


@dataclass
class Instance:
    instance_id: int
    category: str
    room: str
    colour: str
    material: str
    size: str                     # "small" | "" | "large"
    color: np.ndarray             # [3] rgb 0..1 (main albedo)
    split: str
    is_structure: bool
    parts: list[Part] = field(default_factory=list)
    place: str = "floor"
    support_id: int = -1
    support_y: float = 0.0        # height of the top surface for small objects
    obstacle: bool = True
    facing: int = 0               # k x 90 deg rotation about y of the local +z (front)

    @property
    def attributes(self) -> str:
        return f"{self.colour} {self.material}".strip()

    @property
    def box_min(self) -> np.ndarray:
        return np.min([p.lo for p in self.parts], axis=0)

    @property
    def box_max(self) -> np.ndarray:
        return np.max([p.hi for p in self.parts], axis=0)

    @property
    def center(self) -> np.ndarray:
        return (self.box_min + self.box_max) / 2


@dataclass
class House:
    seed: int
    width: float
    depth: float
    wall_height: float
    rooms: list[Room]
    doors: list[Door]
    instances: list[Instance]
    grid: Grid
    room_map: np.ndarray          # [Gz, Gx] int16 room index of the cell centre, -1 outside
    obstacle_map: np.ndarray      # [Gz, Gx] bool footprint of walls and furniture below AGENT_HEIGHT_M

    @property
    def floor_y(self) -> float:
        return 0.0

    @property
    def floor_area(self) -> float:
        return float(sum(r.area for r in self.rooms))

    def navigable(self, radius_m: float) -> np.ndarray:
        """[Gz, Gx] bool: cells where an agent disc of ``radius_m`` fits inside the house."""
        inside = self.room_map >= 0
        blocked = ndimage.binary_dilation(self.obstacle_map | ~inside, structure=disk(radius_m / self.grid.cell_m))
        return inside & ~blocked

    def mesh(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """All parts as one triangle mesh: (vertices [V,3] f32, triangles [T,3] i32,
        tri_instance [T] i32, tri_colour [T,3] f32, tri_texture [T] i16)."""
        vs, ts, ti, tc, tt = [], [], [], [], []
        nv = 0
        for inst in self.instances:
            for p in inst.parts:
                v, t = part_mesh(p)
                vs.append(v)
                ts.append(t + nv)
                nv += len(v)
                ti.append(np.full(len(t), inst.instance_id, np.int32))
                tc.append(np.broadcast_to(p.colour, (len(t), 3)))
                tt.append(np.full(len(t), p.texture, np.int16))
        return (np.concatenate(vs).astype(np.float32), np.concatenate(ts).astype(np.int32), np.concatenate(ti),
                np.concatenate(tc).astype(np.float32), np.concatenate(tt))

    def instances_table(self) -> pd.DataFrame:
        """The ``instances.parquet`` table (see docs/architecture.md)."""
        rows = []
        for i in self.instances:
            rows.append({
                "instance_id": np.int32(i.instance_id), "category": i.category, "room": i.room,
                "attributes": i.attributes, "colour": i.colour, "material": i.material, "size": i.size,
                "color": [float(c) for c in i.color], "split": i.split, "is_structure": bool(i.is_structure),
                "place": i.place, "support_id": np.int32(i.support_id),
                "box_min": [float(v) for v in i.box_min], "box_max": [float(v) for v in i.box_max],
                "center": [float(v) for v in i.center],
            })
        return pd.DataFrame(rows)

    def room_of(self, x: float, z: float) -> Room | None:
        for r in self.rooms:
            if r.x0 <= x <= r.x1 and r.z0 <= z <= r.z1:
                return r
        return None


# ------------------------------------------------------------------------------------------
# object builders: local frame, x in [-w/2, w/2], z in [-d/2, d/2] (front = +z), y in [0, h]
# ------------------------------------------------------------------------------------------

def _b(lo, hi, colour, tex, shape="box"):
    return (shape, np.asarray(lo, float), np.asarray(hi, float), np.asarray(colour, float), tex)


DARK = (0.12, 0.11, 0.10)
WHITE = (0.92, 0.92, 0.90)
METAL = (0.65, 0.66, 0.68)


def build_local(shape: str, w: float, d: float, h: float, col, tex: int, rng: np.random.Generator) -> list:
    """Local parts of one object (see module docs for the frame)."""
    W, D = w / 2, d / 2
    P = []
    if shape == "box":
        P.append(_b((-W, 0, -D), (W, h, D), col, tex))
    elif shape == "table":
        top = min(0.04, h * 0.3)
        P.append(_b((-W, h - top, -D), (W, h, D), col, tex))
        lw = min(0.05, w * 0.15)
        for sx in (-1, 1):
            for sz in (-1, 1):
                cx, cz = sx * (W - lw), sz * (D - lw)
                P.append(_b((cx - lw / 2, 0, cz - lw / 2), (cx + lw / 2, h - top, cz + lw / 2), col, tex))
    elif shape == "chair":
        seat = 0.46
        P.append(_b((-W, seat - 0.05, -D), (W, seat, D), col, tex))
        for sx in (-1, 1):
            for sz in (-1, 1):
                cx, cz = sx * (W - 0.03), sz * (D - 0.03)
                P.append(_b((cx - 0.02, 0, cz - 0.02), (cx + 0.02, seat - 0.05, cz + 0.02), col, tex))
        P.append(_b((-W, seat, -D), (W, h, -D + 0.05), col, tex))
    elif shape == "stool":
        P.append(_b((-W, h - 0.05, -D), (W, h, D), col, tex, "cyl"))
        P.append(_b((-0.03, 0.03, -0.03), (0.03, h - 0.05, 0.03), METAL, T["metal"], "cyl"))
        P.append(_b((-W * 0.8, 0, -D * 0.8), (W * 0.8, 0.03, D * 0.8), METAL, T["metal"], "cyl"))
    elif shape == "couch":
        arm = min(0.16, w * 0.15)
        P.append(_b((-W, 0, -D), (W, 0.1, D), DARK, T["wood"]))
        P.append(_b((-W, 0.1, -D), (W, 0.42, D), col, tex))
        P.append(_b((-W, 0.42, -D), (W, h, -D + 0.2), col, tex))
        for sx in (-1, 1):
            x0, x1 = (W - arm, W) if sx > 0 else (-W, -W + arm)
            P.append(_b((x0, 0.42, -D + 0.2), (x1, 0.62, D), col, tex))
    elif shape == "bed":
        P.append(_b((-W, 0, -D), (W, 0.3, D), col, tex))
        P.append(_b((-W + 0.03, 0.3, -D + 0.08), (W - 0.03, 0.55, D - 0.03), WHITE, T["fabric"]))
        P.append(_b((-W, 0, -D), (W, h, -D + 0.08), col, tex))
    elif shape in ("cabinet", "dresser"):
        P.append(_b((-W, 0, -D), (W, h, D - 0.02), col, tex))
        n = 3 if shape == "dresser" else 1
        for k in range(n):
            y = h * (k + 0.6) / (n + 0.2)
            P.append(_b((-0.08, y - 0.015, D - 0.02), (0.08, y + 0.015, D), METAL, T["metal"]))
    elif shape == "display":
        P.append(_b((-W, 0, -D), (W, h, -D + 0.03), col, tex))
        for sx in (-1, 1):
            x0, x1 = (W - 0.03, W) if sx > 0 else (-W, -W + 0.03)
            P.append(_b((x0, 0, -D), (x1, h, D), col, tex))
        for k in range(4):
            y = k * (h - 0.03) / 3
            P.append(_b((-W, y, -D), (W, y + 0.03, D), col, tex))
        P.append(_b((-W, 0.03, D - 0.01), (W, h - 0.03, D), (0.7, 0.85, 0.88), T["glass"]))
    elif shape == "shelf":
        P.append(_b((-W, 0, -D), (W, h, -D + 0.02), col, tex))
        for sx in (-1, 1):
            x0, x1 = (W - 0.03, W) if sx > 0 else (-W, -W + 0.03)
            P.append(_b((x0, 0, -D), (x1, h, D), col, tex))
        nb = 4
        for k in range(nb + 1):
            y = k * (h - 0.03) / nb
            P.append(_b((-W, y, -D), (W, y + 0.03, D), col, tex))
        for k in range(nb):  # books on the boards
            y = k * (h - 0.03) / nb + 0.03
            x = -W + 0.05
            while x < W - 0.1:
                bw = float(rng.uniform(0.03, 0.07))
                bh = float(rng.uniform(0.15, 0.25))
                bc = cat.COLOURS[list(cat.COLOURS)[int(rng.integers(len(cat.COLOURS)))]]
                P.append(_b((x, y, -D + 0.03), (x + bw, y + min(bh, h / nb - 0.06), D - 0.06), bc, T["plastic"]))
                x += bw + float(rng.uniform(0.0, 0.08))
    elif shape == "bathtub":
        wt = 0.07
        P.append(_b((-W, 0, -D), (W, 0.08, D), col, tex))
        P.append(_b((-W, 0, -D), (W, h, -D + wt), col, tex))
        P.append(_b((-W, 0, D - wt), (W, h, D), col, tex))
        P.append(_b((-W, 0, -D), (-W + wt, h, D), col, tex))
        P.append(_b((W - wt, 0, -D), (W, h, D), col, tex))
    elif shape == "shower":
        P.append(_b((-W, 0, -D), (W, 0.08, D), WHITE, T["ceramic"]))
        P.append(_b((-W, 0.08, D - 0.01), (W, h, D), col, tex))
        P.append(_b((-W, 0.08, -D), (-W + 0.01, h, D), col, tex))
        P.append(_b((-0.05, h - 0.2, -D), (0.05, h - 0.15, -D + 0.25), METAL, T["metal"]))
    elif shape == "toilet":
        P.append(_b((-W * 0.6, 0, -D * 0.2), (W * 0.6, 0.4, D), col, tex, "cyl"))
        P.append(_b((-W, 0, -D), (W, h, -D + 0.2), col, tex))
    elif shape == "washbasin":
        P.append(_b((-0.08, 0, -D * 0.5), (0.08, h - 0.15, -D * 0.5 + 0.16), col, tex, "cyl"))
        P.append(_b((-W, h - 0.15, -D), (W, h, D), col, tex))
        P.append(_b((-0.02, h, -D + 0.02), (0.02, h + 0.15, -D + 0.08), METAL, T["metal"]))
    elif shape == "stove":
        P.append(_b((-W, 0, -D), (W, h, D - 0.02), col, tex))
        P.append(_b((-W + 0.05, 0.12, D - 0.02), (W - 0.05, h - 0.2, D), DARK, T["glass"]))
        for sx in (-1, 1):
            for sz in (-1, 1):
                cx, cz = sx * W / 2, sz * D / 2
                P.append(_b((cx - 0.09, h, cz - 0.09), (cx + 0.09, h + 0.015, cz + 0.09), DARK, T["metal"], "cyl"))
    elif shape == "washer":
        P.append(_b((-W, 0, -D), (W, h, D - 0.02), col, tex))
        P.append(_b((-0.18, h * 0.2, D - 0.02), (0.18, h * 0.2 + 0.36, D), DARK, T["glass"]))
        P.append(_b((-W + 0.05, h - 0.1, D - 0.02), (-W + 0.25, h - 0.04, D), METAL, T["metal"]))
    elif shape == "basket":
        P.append(_b((-W, 0, -D), (W, h, D), col, tex, "cyl"))
    elif shape == "cylinder":
        P.append(_b((-W, 0, -D), (W, h, D), col, tex, "cyl"))
    elif shape == "plant":
        ph = h * 0.35
        P.append(_b((-W * 0.55, 0, -D * 0.55), (W * 0.55, ph, D * 0.55), col, tex, "cyl"))
        leaf = (0.15 + 0.1 * rng.random(), 0.45 + 0.15 * rng.random(), 0.15)
        P.append(_b((-W, ph, -D), (W, h, D), leaf, T["leaf"], "sphere"))
    elif shape == "lamp":
        P.append(_b((-W * 0.5, 0, -D * 0.5), (W * 0.5, 0.04, D * 0.5), METAL, T["metal"], "cyl"))
        P.append(_b((-0.015, 0.04, -0.015), (0.015, h * 0.75, 0.015), METAL, T["metal"], "cyl"))
        P.append(_b((-W, h * 0.7, -D), (W, h, D), col, tex, "cyl"))
    elif shape == "fireplace":
        P.append(_b((-W, 0, -D), (W, h, D - 0.05), col, tex))
        P.append(_b((-W * 0.5, 0, D - 0.05), (W * 0.5, h * 0.55, D - 0.04), DARK, T["metal"]))
        P.append(_b((-W - 0.05, h, -D), (W + 0.05, h + 0.05, D), col, tex))
    elif shape == "piano":
        P.append(_b((-W, 0.0, -D), (W, h, -D + 0.35), col, tex))
        P.append(_b((-W, 0.65, -D + 0.35), (W, 0.72, D), WHITE, T["plastic"]))
        P.append(_b((-W, 0.0, D - 0.06), (-W + 0.05, 0.65, D), col, tex))
        P.append(_b((W - 0.05, 0.0, D - 0.06), (W, 0.65, D), col, tex))
    elif shape == "guitar":
        P.append(_b((-W, 0, -D), (W, h * 0.45, D), col, tex, "sphere"))
        P.append(_b((-0.03, h * 0.4, -0.02), (0.03, h, 0.02), DARK, T["wood"]))
    elif shape == "tv":
        P.append(_b((-W, 0.05, -D), (W, h, D), DARK, T["plastic"]))
        P.append(_b((-W + 0.02, 0.07, D - 0.002), (W - 0.02, h - 0.02, D + 0.003), (0.12, 0.18, 0.3), T["screen"]))
        P.append(_b((-0.12, 0, -0.08), (0.12, 0.05, 0.08), DARK, T["plastic"]))
    elif shape == "microwave":
        P.append(_b((-W, 0, -D), (W, h, D - 0.01), col, tex))
        P.append(_b((-W + 0.03, 0.04, D - 0.01), (W * 0.4, h - 0.04, D), DARK, T["glass"]))
    elif shape == "teddy":
        P.append(_b((-W, 0, -D), (W, h * 0.6, D), col, tex, "sphere"))
        P.append(_b((-W * 0.7, h * 0.5, -D * 0.8), (W * 0.7, h, D * 0.8), col, tex, "sphere"))
    elif shape == "globe":
        P.append(_b((-W * 0.4, 0, -D * 0.4), (W * 0.4, 0.03, D * 0.4), DARK, T["metal"], "cyl"))
        P.append(_b((-0.01, 0.03, -0.01), (0.01, h - W, 0.01), DARK, T["metal"], "cyl"))
        P.append(_b((-W, h - 2 * W, -D), (W, h, D), (0.2, 0.45, 0.7), T["marble"], "sphere"))
    elif shape == "picture":
        P.append(_b((-W, 0, -D), (W, h, D - 0.005), col, tex))
        art = (rng.random(3) * 0.7 + 0.15)
        P.append(_b((-W + 0.04, 0.04, D - 0.005), (W - 0.04, h - 0.04, D), art, T["picture"]))
    elif shape == "mirror":
        P.append(_b((-W, 0, -D), (W, h, D - 0.005), col, tex))
        P.append(_b((-W + 0.03, 0.03, D - 0.005), (W - 0.03, h - 0.03, D), (0.75, 0.8, 0.85), T["mirror"]))
    elif shape == "clock":
        P.append(_b((-W, 0, -D), (W, h, D - 0.005), col, tex))
        P.append(_b((-W + 0.03, 0.03, D - 0.005), (W - 0.03, h - 0.03, D), WHITE, T["ceramic"]))
        P.append(_b((-0.005, h / 2, D), (0.005, h - 0.06, D + 0.004), DARK, T["metal"]))
    elif shape == "towel":
        P.append(_b((-W - 0.03, h - 0.03, -D), (W + 0.03, h, D), METAL, T["metal"]))
        P.append(_b((-W, 0, -D + 0.01), (W, h - 0.03, D), col, tex))
    elif shape == "window":
        P.append(_b((-W, 0, -D), (W, h, D - 0.01), col, tex))
        P.append(_b((-W + 0.05, 0.05, D - 0.01), (W - 0.05, h - 0.05, D), (0.7, 0.85, 1.0), T["window"]))
        P.append(_b((-0.02, 0.05, D - 0.012), (0.02, h - 0.05, D + 0.005), col, tex))
    else:
        raise ValueError(f"unknown shape {shape!r}")
    return P


def _place_parts(local: list, k: int, cx: float, y0: float, cz: float, colour_tex: tuple | None = None) -> list[Part]:
    """Rotate local parts by k x 90 deg about y (local +z -> world +z, +x, -z, -x for k = 0..3) and translate."""
    out = []
    for shape, lo, hi, col, tex in local:
        corners = np.array([[lo[0], lo[2]], [hi[0], lo[2]], [lo[0], hi[2]], [hi[0], hi[2]]])
        for _ in range(k % 4):
            corners = np.stack([corners[:, 1], -corners[:, 0]], axis=1)  # (x, z) -> (z, -x)
        mn, mx = corners.min(0), corners.max(0)
        out.append(Part(shape, np.array([cx + mn[0], y0 + lo[1], cz + mn[1]]),
                        np.array([cx + mx[0], y0 + hi[1], cz + mx[1]]), col, tex))
    return out


def _footprint(w: float, d: float, k: int) -> tuple[float, float]:
    return (w, d) if k % 2 == 0 else (d, w)


# ------------------------------------------------------------------------------------------
# generator
# ------------------------------------------------------------------------------------------

class _Builder:
    def __init__(self, cfg: SceneConfig, rng: np.random.Generator):
        self.cfg, self.rng = cfg, rng
        self.instances: list[Instance] = []
        self.used_looks: dict[str, set] = {}

    def new_instance(self, category: str, room: str, size_frac: float, parts_fn, place: str) -> Instance:
        c = cat.CATEGORIES[category]
        used = self.used_looks.setdefault(category, set())
        options = [(m, col) for m in c.materials for col in cat.MATERIALS[m][1]]
        fresh = [o for o in options if o not in used] or options
        mat, colour = fresh[int(self.rng.integers(len(fresh)))]
        used.add((mat, colour))
        rgb = np.asarray(cat.COLOURS[colour]) * float(self.rng.uniform(0.92, 1.05))
        tex = T[cat.MATERIALS[mat][0]]
        size = "small" if size_frac < 1 / 3 else ("large" if size_frac > 2 / 3 else "")
        inst = Instance(len(self.instances), category, room, colour, mat, size, np.clip(rgb, 0, 1), c.split, False,
                        place=place, obstacle=c.obstacle)
        inst.parts = parts_fn(rgb, tex)
        return inst

    def sample_size(self, category: str) -> tuple[float, float, float, float]:
        c = cat.CATEGORIES[category]
        u = self.rng.random(3)
        dims = [lo + (hi - lo) * ui for (lo, hi), ui in zip(c.size, u)]
        return dims[0], dims[1], dims[2], float(u.mean())


def _bsp(cfg: SceneConfig, rng: np.random.Generator, W: float, D: float,
         n_rooms: int) -> list[tuple[float, float, float, float]]:
    rects = [(0.0, 0.0, W, D)]
    m = cfg.min_room_m
    while len(rects) < n_rooms:
        order = sorted(range(len(rects)), key=lambda i: -(rects[i][2] - rects[i][0]) * (rects[i][3] - rects[i][1]))
        done = False
        for i in order:
            x0, z0, x1, z1 = rects[i]
            w, d = x1 - x0, z1 - z0
            axes = [a for a, L in (("x", w), ("z", d)) if L >= 2 * m]
            if not axes:
                continue
            axis = "x" if (w >= d and "x" in axes) or "z" not in axes else "z"
            L = w if axis == "x" else d
            lo, hi = max(0.35, m / L), min(0.65, 1 - m / L)
            f = float(rng.uniform(lo, hi)) if hi > lo else 0.5
            s = round((x0 if axis == "x" else z0) + f * L, 1)
            if axis == "x":
                rects[i:i + 1] = [(x0, z0, s, z1), (s, z0, x1, z1)]
            else:
                rects[i:i + 1] = [(x0, z0, x1, s), (x0, s, x1, z1)]
            done = True
            break
        if not done:
            break
    return rects


def _room_types(n: int, rects: list, rng: np.random.Generator) -> list[str]:
    prio = ["living room", "kitchen", "bedroom", "bathroom", "dining room", "bedroom", "office", "hallway",
            "laundry room", "bedroom", "bathroom", "office"]
    types = (prio * 2)[:n]
    big = {"living room": 0, "dining room": 1, "bedroom": 2, "kitchen": 3, "office": 4, "hallway": 5,
           "laundry room": 6, "bathroom": 7}
    types.sort(key=lambda t: big[t])
    order = sorted(range(n), key=lambda i: -(rects[i][2] - rects[i][0]) * (rects[i][3] - rects[i][1]))
    out = [""] * n
    for t, i in zip(types, order):
        out[i] = t
    return out


def house_size(cfg: SceneConfig, seed: int | None = None) -> tuple[int, float]:
    """(room count, footprint area m^2) of the house of ``cfg``: ``n_rooms`` / ``area_m2``, or, when
    ``n_rooms_max > n_rooms``, from the seed: rooms = n_rooms + seed mod (n_rooms_max - n_rooms + 1), so
    consecutive seeds cycle through every size, and area = rooms x area_per_room_m2 x U(1 -+ area_jitter)
    (a random stream separate from the layout's)."""
    seed = cfg.seed if seed is None else seed
    if cfg.n_rooms_max <= cfg.n_rooms:
        return int(cfg.n_rooms), float(cfg.area_m2)
    n = int(cfg.n_rooms) + int(seed) % (int(cfg.n_rooms_max) - int(cfg.n_rooms) + 1)
    rng = np.random.default_rng([int(seed), 0x5123])
    area = n * float(cfg.area_per_room_m2) * float(rng.uniform(1 - cfg.area_jitter, 1 + cfg.area_jitter))
    return n, round(area, 1)


def generate_house(cfg: SceneConfig, seed: int | None = None) -> House:
    """Generate the house of ``cfg`` (seeded by ``cfg.seed`` unless ``seed`` is given). Deterministic."""
    seed = cfg.seed if seed is None else seed
    n_rooms, area_m2 = house_size(cfg, seed)
    if n_rooms < 1:
        raise UserError(f"scene.n_rooms={n_rooms}: a house needs at least one room; set scene.n_rooms >= 1")
    if area_m2 < n_rooms * cfg.min_room_m ** 2:
        raise UserError(f"scene.area_m2={area_m2} is too small for {n_rooms} rooms of at least "
                        f"{cfg.min_room_m} m; raise scene.area_m2 (area_per_room_m2) or lower scene.n_rooms / "
                        "scene.min_room_m")
    rng = np.random.default_rng(seed)
    aspect = float(rng.uniform(1.0, max(cfg.aspect_max, 1.0)))
    W = round(float(np.sqrt(area_m2 * aspect)), 1)
    D = round(float(area_m2 / W), 1)
    rects = _bsp(cfg, rng, W, D, n_rooms)
    types = _room_types(len(rects), rects, rng)
    counts: dict[str, int] = {}
    rooms = []
    for i, (r, t) in enumerate(zip(rects, types)):
        counts[t] = counts.get(t, 0) + 1
        name = t if counts[t] == 1 else f"{t} {counts[t]}"
        rooms.append(Room(i, t, name, *r))
    doors = _doors(cfg, rng, rooms)

    m = GRID_MARGIN_M
    gx, gz = int(np.ceil((W + 2 * m) / CELL_M)) + 1, int(np.ceil((D + 2 * m) / CELL_M)) + 1
    grid = Grid(-m, -m, CELL_M, (gz, gx))
    room_map = np.full(grid.shape, -1, np.int16)
    for r in rooms:
        sl = grid.rect_slices(r.x0, r.z0, r.x1, r.z1, conservative=False)
        room_map[sl] = r.index

    b = _Builder(cfg, rng)
    _structure(cfg, rng, b, rooms, doors, W, D)
    obstacle = np.zeros(grid.shape, bool)
    for inst in b.instances:
        _stamp(grid, obstacle, inst, full_box=False)
    house = House(seed, W, D, cfg.wall_height_m, rooms, doors, b.instances, grid, room_map, obstacle)
    _furnish(cfg, rng, b, house)
    house.obstacle_map = np.zeros(grid.shape, bool)
    for inst in b.instances:
        _stamp(grid, house.obstacle_map, inst, full_box=not inst.is_structure)
    return house


def _stamp(grid: Grid, occ: np.ndarray, inst: Instance, full_box: bool) -> None:
    """Mark the ground footprint of the parts of ``inst`` that block the agent."""
    if not inst.obstacle:
        return
    if full_box:
        lo, hi = inst.box_min, inst.box_max
        if lo[1] < AGENT_HEIGHT_M and hi[1] > 0.02:
            occ[grid.rect_slices(lo[0], lo[2], hi[0], hi[2])] = True
        return
    for p in inst.parts:
        if p.lo[1] < AGENT_HEIGHT_M and p.hi[1] > 0.02:
            occ[grid.rect_slices(p.lo[0], p.lo[2], p.hi[0], p.hi[2])] = True


def _doors(cfg: SceneConfig, rng: np.random.Generator, rooms: list[Room]) -> list[Door]:
    need = cfg.door_width_m + 0.5
    cands = []
    for a in rooms:
        for b in rooms:
            if b.index <= a.index:
                continue
            for (ea, eb, along) in ((a.x1, b.x0, "z"), (b.x1, a.x0, "z"), (a.z1, b.z0, "x"), (b.z1, a.z0, "x")):
                if abs(ea - eb) > 1e-6:
                    continue
                if along == "z":
                    lo, hi = max(a.z0, b.z0), min(a.z1, b.z1)
                else:
                    lo, hi = max(a.x0, b.x0), min(a.x1, b.x1)
                if hi - lo >= need:
                    cands.append((a.index, b.index, along, ea, lo, hi))
    # random spanning tree from the living room (index of the largest room), then extra doors
    order = list(rng.permutation(len(cands)))
    parent = list(range(len(rooms)))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    chosen, rest = [], []
    for ci in order:
        a, bi = cands[ci][0], cands[ci][1]
        ra, rb = find(a), find(bi)
        if ra != rb:
            parent[ra] = rb
            chosen.append(cands[ci])
        else:
            rest.append(cands[ci])
    if len({find(i) for i in range(len(rooms))}) > 1:
        raise UserError(f"scene.seed={cfg.seed}: generated rooms are not all connected by doors; "
                        f"try another scene.seed or lower scene.min_room_m / scene.door_width_m")
    pairs = {(c[0], c[1]) for c in chosen}
    for c in rest:
        if (c[0], c[1]) not in pairs and rng.random() < cfg.extra_door_prob:
            chosen.append(c)
            pairs.add((c[0], c[1]))
    doors = []
    for a, bi, along, coord, lo, hi in chosen:
        margin = cfg.door_width_m / 2 + 0.25
        pos = float(rng.uniform(lo + margin, hi - margin))
        if along == "z":
            doors.append(Door(coord, pos, "z", (a, bi), cfg.door_width_m))
        else:
            doors.append(Door(pos, coord, "x", (a, bi), cfg.door_width_m))
    return doors


def _edges(r: Room):
    """(name, along, coord, lo, hi, inward facing k) of the four walls of a room."""
    return [("south", "x", r.z0, r.x0, r.x1, 0), ("north", "x", r.z1, r.x0, r.x1, 2),
            ("west", "z", r.x0, r.z0, r.z1, 1), ("east", "z", r.x1, r.z0, r.z1, 3)]


def _edge_doors(r: Room, doors: list[Door], along: str, coord: float) -> list[tuple[float, float]]:
    gaps = []
    for d in doors:
        if r.index not in d.rooms or d.along != along:
            continue
        if along == "x" and abs(d.z - coord) < 1e-6:
            gaps.append((d.x - d.width / 2, d.x + d.width / 2))
        if along == "z" and abs(d.x - coord) < 1e-6:
            gaps.append((d.z - d.width / 2, d.z + d.width / 2))
    return sorted(gaps)


def _structure(cfg, rng, b: _Builder, rooms: list[Room], doors: list[Door], W: float, D: float) -> None:
    t = cfg.wall_thickness_m / 2
    H = cfg.wall_height_m
    for r in rooms:
        ftex = cat.ROOM_FLOOR[r.type]
        fcol = np.asarray(cat.ROOM_FLOOR_COLOUR[ftex][int(rng.integers(3))])
        floor = Instance(len(b.instances), "floor", r.name, "", "tiled" if ftex == "tile" else "wooden", "",
                         fcol, "seen", True, place="structure", obstacle=False)
        floor.parts = [Part("box", np.array([r.x0, -0.05, r.z0]), np.array([r.x1, 0.0, r.z1]), fcol, T[ftex])]
        b.instances.append(floor)
        wcol = np.asarray(cat.WALL_COLOURS[int(rng.integers(len(cat.WALL_COLOURS)))])
        wall = Instance(len(b.instances), "wall", r.name, "", "painted", "", wcol, "seen", True, place="structure")
        for _, along, coord, lo, hi, k in _edges(r):
            gaps = _edge_doors(r, doors, along, coord)
            inward = 1.0 if k in (0, 1) else -1.0
            c0, c1 = sorted((coord, coord + inward * t))
            if along == "z":  # trim so that x-running walls own the corners
                lo, hi = lo + t, hi - t
            pieces, cur = [], lo
            for g0, g1 in gaps:
                pieces.append((cur, g0, 0.0, H))
                pieces.append((g0, g1, cfg.door_height_m, H))
                cur = g1
            pieces.append((cur, hi, 0.0, H))
            for a0, a1, y0, y1 in pieces:
                if a1 - a0 <= 1e-6:
                    continue
                if along == "x":
                    wall.parts.append(Part("box", np.array([a0, y0, c0]), np.array([a1, y1, c1]), wcol, T["plaster"]))
                else:
                    wall.parts.append(Part("box", np.array([c0, y0, a0]), np.array([c1, y1, a1]), wcol, T["plaster"]))
        b.instances.append(wall)
        ceil = Instance(len(b.instances), "ceiling", r.name, "", "painted", "", np.array([0.93, 0.93, 0.92]), "seen",
                        True, place="structure", obstacle=False)
        ceil.parts = [Part("box", np.array([r.x0, H, r.z0]), np.array([r.x1, H + 0.05, r.z1]), ceil.color,
                           T["ceiling"])]
        b.instances.append(ceil)


def _connected_ok(house: House, occ: np.ndarray, clearance_m: float) -> bool:
    inside = house.room_map >= 0
    nav = inside & ~ndimage.binary_dilation(occ | ~inside, structure=disk(clearance_m / house.grid.cell_m))
    lab, n = ndimage.label(nav)
    if n == 0:
        return False
    ids = set()
    for d in house.doors:
        r, c = house.grid.to_cell(d.x, d.z)
        if not nav[r, c]:
            return False
        ids.add(int(lab[r, c]))
    if len(ids) > 1:
        return False
    main = ids.pop() if ids else int(np.argmax(np.bincount(lab.ravel())[1:]) + 1)
    main_n = int((lab == main).sum())
    # every room keeps a reachable floor patch, and almost all free floor stays connected
    for room in house.rooms:
        if not ((lab == main) & (house.room_map == room.index)).any():
            return False
    return main_n >= 0.97 * int(nav.sum())


def _furnish(cfg: SceneConfig, rng: np.random.Generator, b: _Builder, house: House) -> None:
    grid = house.grid
    t = cfg.wall_thickness_m / 2
    clearance = 0.25
    occ = house.obstacle_map.copy()        # walls + furniture (for connectivity)
    used = np.zeros(grid.shape, bool)      # furniture footprints (for overlap tests; rugs separate)
    keepout = np.zeros(grid.shape, bool)   # in front of doors
    for d in house.doors:
        hw, deep = d.width / 2 + 0.15, 0.9
        if d.along == "x":
            keepout[grid.rect_slices(d.x - hw, d.z - deep, d.x + hw, d.z + deep)] = True
        else:
            keepout[grid.rect_slices(d.x - deep, d.z - hw, d.x + deep, d.z + hw)] = True
    wall_spans: dict[tuple[int, str], list[tuple[float, float, float]]] = {}  # (room, edge) -> (a0, a1, top y)

    def try_floor(room: Room, category: str, at: tuple | None = None) -> Instance | None:
        c = cat.CATEGORIES[category]
        for attempt in range(40):
            w, d, h, sf = b.sample_size(category)
            if at is not None:
                cx, cz, k = at
                edge = None
            elif c.anchor == "wall" or (c.anchor == "center" and category == "chair" and rng.random() < 0.5):
                ename, along, coord, lo, hi, k = _edges(room)[int(rng.integers(4))]
                fw, fd = _footprint(w, d, k)
                inward = 1.0 if k in (0, 1) else -1.0
                off = coord + inward * (t + 0.02 + (fd if along == "x" else fw) / 2)
                span = fw if along == "x" else fd
                a = float(rng.uniform(lo + t + span / 2 + 0.02, hi - t - span / 2 - 0.02)) if hi - lo > span + 2 * t + 0.05 else None
                if a is None:
                    continue
                cx, cz = (a, off) if along == "x" else (off, a)
                edge = (room.index, ename, a - span / 2, a + span / 2)
            else:
                k = int(rng.integers(4))
                fw, fd = _footprint(w, d, k)
                m = 0.6
                if room.x1 - room.x0 < fw + 2 * m or room.z1 - room.z0 < fd + 2 * m:
                    continue
                cx = float(rng.uniform(room.x0 + m + fw / 2, room.x1 - m - fw / 2))
                cz = float(rng.uniform(room.z0 + m + fd / 2, room.z1 - m - fd / 2))
                edge = None
            fw, fd = _footprint(w, d, k)
            x0, x1, z0, z1 = cx - fw / 2, cx + fw / 2, cz - fd / 2, cz + fd / 2
            if x0 < room.x0 + t or x1 > room.x1 - t or z0 < room.z0 + t or z1 > room.z1 - t:
                continue
            sl = grid.rect_slices(x0 - 0.03, z0 - 0.03, x1 + 0.03, z1 + 0.03)
            if c.obstacle and (used[sl].any() or keepout[sl].any()):
                continue
            if not c.obstacle and keepout[sl].any():
                continue
            if c.obstacle:
                trial = occ.copy()
                trial[grid.rect_slices(x0, z0, x1, z1)] = True
                if not _connected_ok(house, trial, clearance):
                    continue

            def parts_fn(rgb, tex, w=w, d=d, h=h, k=k, cx=cx, cz=cz):
                return _place_parts(build_local(c.shape, w, d, h, rgb, tex, rng), k, cx, 0.0, cz)

            inst = b.new_instance(category, room.name, sf, parts_fn, "floor")
            inst.facing = k
            inst.support_y = {"bed": 0.55, "couch": 0.42}.get(c.shape, h)
            b.instances.append(inst)
            if c.obstacle:
                occ[grid.rect_slices(x0, z0, x1, z1)] = True
                used[grid.rect_slices(x0, z0, x1, z1)] = True
            if edge is not None and h > 0.8:
                wall_spans.setdefault((edge[0], edge[1]), []).append((edge[2], edge[3], h))
            return inst
        return None

    for room in house.rooms:
        wanted = []
        for category, (lo, hi) in cat.ROOM_FURNITURE[room.type].items():
            n = int(rng.integers(lo, hi + 1))
            n = int(np.floor(n * cfg.furniture_density + rng.random() * (cfg.furniture_density % 1.0 > 0)))
            wanted += [category] * n
        # big things first, rugs first of all (they do not block)
        wanted.sort(key=lambda c: (cat.CATEGORIES[c].obstacle, -np.prod([s[1] for s in cat.CATEGORIES[c].size])))
        for category in wanted:
            inst = try_floor(room, category)
            if inst is None:
                continue
            if category == "table" and room.type in ("dining room", "kitchen"):
                _chairs_around(inst, room, try_floor)
            if category == "desk":
                _chairs_around(inst, room, try_floor, only_front=True)
        _wall_objects(cfg, rng, b, house, room, wall_spans)
    _small_objects(cfg, rng, b)


def _chairs_around(table: Instance, room: Room, try_floor, only_front: bool = False) -> None:
    lo, hi = table.box_min, table.box_max
    cx, cz = (lo[0] + hi[0]) / 2, (lo[2] + hi[2]) / 2
    wx, wz = hi[0] - lo[0], hi[2] - lo[2]
    seats = []
    if only_front:
        k = table.facing
        dx, dz = [(0, 1), (1, 0), (0, -1), (-1, 0)][k]
        seats.append((cx + dx * (wx / 2 + 0.36), cz + dz * (wz / 2 + 0.36), (k + 2) % 4))
    else:
        long_x = wx >= wz
        n = 2 if (wx if long_x else wz) > 1.3 else 1
        for i in range(n):
            f = (i + 0.5) / n - 0.5
            if long_x:
                seats += [(cx + f * wx, lo[2] - 0.36, 0), (cx + f * wx, hi[2] + 0.36, 2)]
            else:
                seats += [(lo[0] - 0.36, cz + f * wz, 1), (hi[0] + 0.36, cz + f * wz, 3)]
    for s in seats:
        try_floor(room, "chair", at=s)


def _wall_objects(cfg, rng, b: _Builder, house: House, room: Room, wall_spans) -> None:
    t = cfg.wall_thickness_m / 2
    W, D = house.width, house.depth
    jobs = []
    exterior = [e for e in _edges(room) if (e[1] == "x" and (abs(e[2]) < 1e-6 or abs(e[2] - D) < 1e-6))
                or (e[1] == "z" and (abs(e[2]) < 1e-6 or abs(e[2] - W) < 1e-6))]
    for _ in range(cfg.windows_per_room if exterior else 0):
        jobs.append(("window", exterior))
    pool = cat.ROOM_WALL[room.type]
    for _ in range(cfg.wall_objects_per_room):
        jobs.append((pool[int(rng.integers(len(pool)))], _edges(room)))
    for category, edges in jobs:
        c = cat.CATEGORIES[category]
        for attempt in range(20):
            ename, along, coord, lo, hi, k = edges[int(rng.integers(len(edges)))]
            w, d, h, sf = b.sample_size(category)
            y0 = float(rng.uniform(*c.mount_y))
            if lo + t + w / 2 + 0.1 > hi - t - w / 2 - 0.1:
                continue
            a = float(rng.uniform(lo + t + w / 2 + 0.1, hi - t - w / 2 - 0.1))
            a0, a1 = a - w / 2, a + w / 2
            spans = wall_spans.setdefault((room.index, ename), [])
            gaps = _edge_doors(room, house.doors, along, coord)
            if any(a0 < g1 + 0.1 and a1 > g0 - 0.1 for g0, g1 in gaps):
                continue
            if any(a0 < s1 + 0.05 and a1 > s0 - 0.05 and (s2 > y0 or s2 < 0) for s0, s1, s2 in spans):
                continue
            inward = 1.0 if k in (0, 1) else -1.0
            off = coord + inward * (t + d / 2)
            cx, cz = (a, off) if along == "x" else (off, a)

            def parts_fn(rgb, tex, w=w, d=d, h=h, k=k, cx=cx, cz=cz, y0=y0):
                return _place_parts(build_local(c.shape, w, d, h, rgb, tex, rng), k, cx, y0, cz)

            inst = b.new_instance(category, room.name, sf, parts_fn, "wall")
            inst.facing = k
            inst.obstacle = False
            inst.support_y = y0 + h
            b.instances.append(inst)
            spans.append((a0, a1, -1.0))  # wall objects block the span at every height
            break


def _small_objects(cfg, rng, b: _Builder) -> None:
    smalls = [c for c in cat.CATEGORIES.values() if c.place == "surface"]
    supports = [i for i in b.instances if not i.is_structure and
                (cat.CATEGORIES[i.category].supports or i.category in ("bed", "couch", "armchair", "wall shelf"))]
    for sup in supports:
        allowed = [c for c in smalls if (sup.category in c.on) or (not c.on and sup.category not in
                                                                     ("bed", "couch", "armchair"))]
        if not allowed:
            continue
        n = int(rng.integers(0, cfg.small_objects_max + 1))
        if sup.category in ("countertop", "cabinet") and n == 0:
            n = 1
        lo, hi = sup.box_min, sup.box_max
        top = sup.support_y
        placed: list[tuple[float, float, float, float]] = []
        for _ in range(n):
            if sup.category == "cabinet" and sup.room.startswith("living room") and not placed:
                choice = cat.CATEGORIES["tv"]
            elif sup.category == "countertop" and not placed:
                choice = cat.CATEGORIES["microwave"]
            else:
                choice = allowed[int(rng.integers(len(allowed)))]
            for attempt in range(10):
                w, d, h, sf = b.sample_size(choice.name)
                k = sup.facing if choice.name in ("tv", "microwave", "printer", "laptop") else int(rng.integers(4))
                fw, fd = _footprint(w, d, k)
                if fw > hi[0] - lo[0] - 0.04 or fd > hi[2] - lo[2] - 0.04:
                    break
                cx = float(rng.uniform(lo[0] + 0.02 + fw / 2, hi[0] - 0.02 - fw / 2))
                cz = float(rng.uniform(lo[2] + 0.02 + fd / 2, hi[2] - 0.02 - fd / 2))
                r = (cx - fw / 2, cz - fd / 2, cx + fw / 2, cz + fd / 2)
                if any(r[0] < q[2] and r[2] > q[0] and r[1] < q[3] and r[3] > q[1] for q in placed):
                    continue

                def parts_fn(rgb, tex, w=w, d=d, h=h, k=k, cx=cx, cz=cz, c=choice):
                    return _place_parts(build_local(c.shape, w, d, h, rgb, tex, rng), k, cx, top, cz)

                inst = b.new_instance(choice.name, sup.room, sf, parts_fn, "surface")
                inst.support_id = sup.instance_id
                inst.obstacle = False
                inst.facing = k
                b.instances.append(inst)
                placed.append(r)
                break
