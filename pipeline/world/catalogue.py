"""Object catalogue of the procedural houses: GOAT-Bench categories, sizes, shapes, looks, splits.

Sizes are metres (width along the object's local x, depth along its local z = its front
direction, height along y). ``place`` says where an instance goes: ``floor`` (furniture, placed
against a wall or in the open), ``surface`` (small objects on top of a supporting instance),
``wall`` (mounted on a wall at ``mount_y`` metres above the floor). Open-vocabulary splits
follow GOAT-Bench: ``seen`` categories are queried by their name, ``synonym`` ones by
:attr:`Category.synonym` (e.g. "sofa" for couch), ``unseen`` ones are absent from any
predefined category list (teddy bear, guitar, ...).
"""

from __future__ import annotations

from dataclasses import dataclass

# colour name -> linear-ish RGB in 0..1
COLOURS: dict[str, tuple[float, float, float]] = {
    "red": (0.72, 0.12, 0.10), "blue": (0.13, 0.30, 0.72), "green": (0.16, 0.52, 0.22),
    "yellow": (0.88, 0.76, 0.18), "white": (0.90, 0.90, 0.88), "black": (0.10, 0.10, 0.11),
    "grey": (0.50, 0.50, 0.52), "brown": (0.45, 0.28, 0.14), "beige": (0.82, 0.74, 0.58),
    "orange": (0.90, 0.45, 0.12), "pink": (0.90, 0.55, 0.65), "purple": (0.45, 0.20, 0.55),
    "teal": (0.10, 0.52, 0.52), "navy": (0.10, 0.14, 0.38), "cream": (0.93, 0.89, 0.76),
    "dark brown": (0.26, 0.16, 0.09), "light brown": (0.68, 0.50, 0.30), "silver": (0.72, 0.73, 0.76),
}

# material name -> (texture code used by the renderer, allowed colours)
MATERIALS: dict[str, tuple[str, tuple[str, ...]]] = {
    "wooden": ("wood", ("brown", "dark brown", "light brown", "white", "black")),
    "leather": ("leather", ("black", "brown", "white", "red", "beige")),
    "fabric": ("fabric", ("blue", "grey", "green", "red", "beige", "yellow", "navy", "pink", "teal")),
    "velvet": ("fabric", ("green", "navy", "purple", "red", "pink")),
    "metal": ("metal", ("grey", "black", "white", "silver")),
    "plastic": ("plastic", ("white", "red", "blue", "green", "yellow", "black", "orange")),
    "ceramic": ("ceramic", ("white", "blue", "green", "cream", "red")),
    "glass": ("glass", ("teal", "green", "blue", "white")),
    "marble": ("marble", ("white", "black", "grey")),
    "wicker": ("wicker", ("beige", "brown", "light brown")),
    "woollen": ("fabric", ("cream", "grey", "red", "blue", "beige")),
    "painted": ("plastic", ("white", "cream", "grey", "black", "blue")),
}

# texture codes -> integer ids used in the triangle material table
TEXTURES = ("plaster", "planks", "tile", "ceiling", "wood", "leather", "fabric", "metal", "plastic",
            "ceramic", "glass", "marble", "wicker", "picture", "screen", "mirror", "window", "leaf")
TEXTURE_ID = {name: i for i, name in enumerate(TEXTURES)}

ROOM_TYPES = ("living room", "kitchen", "bedroom", "bathroom", "dining room", "office", "hallway", "laundry room")


@dataclass(frozen=True)
class Category:
    name: str
    place: str                                  # floor | surface | wall
    size: tuple[tuple[float, float], ...]       # ((wmin, wmax), (dmin, dmax), (hmin, hmax)) metres
    shape: str                                  # builder in pipeline.world.house
    materials: tuple[str, ...]
    split: str = "seen"                         # seen | synonym | unseen
    synonym: str = ""                           # query word for the synonym split
    anchor: str = "wall"                        # floor objects: wall | center
    supports: bool = False                      # small objects may stand on top
    obstacle: bool = True                       # blocks the agent (rugs do not)
    mount_y: tuple[float, float] = (1.2, 1.6)   # wall objects: bottom height range
    on: tuple[str, ...] = ()                    # surface objects: allowed supports (empty = any)


def _c(name, place, size, shape, materials, **kw) -> Category:
    return Category(name, place, size, shape, tuple(materials), **kw)


CATEGORIES: dict[str, Category] = {c.name: c for c in [
    # --- floor furniture -----------------------------------------------------------------------
    _c("bed", "floor", ((1.4, 1.9), (1.9, 2.1), (0.9, 1.2)), "bed", ["wooden", "fabric", "velvet"], supports=False),
    _c("couch", "floor", ((1.7, 2.4), (0.85, 1.0), (0.8, 0.95)), "couch", ["fabric", "leather", "velvet"],
       split="synonym", synonym="sofa"),
    _c("armchair", "floor", ((0.75, 0.95), (0.75, 0.9), (0.8, 1.0)), "couch", ["fabric", "leather", "velvet"]),
    _c("chair", "floor", ((0.42, 0.52), (0.45, 0.55), (0.85, 1.0)), "chair", ["wooden", "metal", "plastic", "fabric"],
       anchor="center"),
    _c("table", "floor", ((1.2, 1.8), (0.8, 1.0), (0.72, 0.78)), "table", ["wooden", "glass", "marble"],
       anchor="center", supports=True),
    _c("coffee table", "floor", ((0.9, 1.2), (0.5, 0.7), (0.4, 0.48)), "table", ["wooden", "glass", "marble"],
       anchor="center", supports=True),
    _c("side table", "floor", ((0.4, 0.55), (0.4, 0.55), (0.5, 0.65)), "table", ["wooden", "metal", "marble"],
       supports=True),
    _c("desk", "floor", ((1.0, 1.5), (0.6, 0.75), (0.72, 0.76)), "table", ["wooden", "metal", "glass"], supports=True),
    _c("cabinet", "floor", ((0.6, 1.2), (0.4, 0.55), (0.7, 1.1)), "cabinet", ["wooden", "painted", "metal"],
       supports=True),
    _c("bathroom cabinet", "floor", ((0.5, 0.9), (0.35, 0.45), (0.75, 0.9)), "cabinet", ["painted", "wooden"],
       supports=True),
    _c("kitchen cabinet", "floor", ((0.8, 1.4), (0.55, 0.62), (0.86, 0.92)), "cabinet", ["painted", "wooden"],
       supports=True),
    _c("display cabinet", "floor", ((0.8, 1.2), (0.4, 0.5), (1.6, 1.9)), "display", ["wooden", "glass"]),
    _c("wardrobe", "floor", ((1.0, 1.8), (0.55, 0.65), (1.9, 2.2)), "cabinet", ["wooden", "painted"]),
    _c("dresser", "floor", ((0.9, 1.4), (0.45, 0.55), (0.75, 0.95)), "dresser", ["wooden", "painted"], supports=True),
    _c("nightstand", "floor", ((0.4, 0.55), (0.35, 0.45), (0.5, 0.65)), "dresser", ["wooden", "painted"],
       supports=True),
    _c("shelf", "floor", ((0.7, 1.2), (0.3, 0.4), (1.4, 2.0)), "shelf", ["wooden", "metal", "painted"],
       supports=True),
    _c("bench", "floor", ((1.0, 1.5), (0.35, 0.45), (0.42, 0.5)), "table", ["wooden", "metal", "leather"]),
    _c("stool", "floor", ((0.35, 0.42), (0.35, 0.42), (0.6, 0.75)), "stool", ["wooden", "metal", "plastic"],
       anchor="center"),
    _c("bathtub", "floor", ((1.5, 1.75), (0.7, 0.8), (0.5, 0.6)), "bathtub", ["ceramic", "plastic"]),
    _c("shower", "floor", ((0.8, 1.0), (0.8, 1.0), (2.0, 2.1)), "shower", ["glass"]),
    _c("toilet", "floor", ((0.38, 0.45), (0.6, 0.7), (0.75, 0.85)), "toilet", ["ceramic"]),
    _c("washbasin", "floor", ((0.5, 0.7), (0.42, 0.5), (0.82, 0.9)), "washbasin", ["ceramic", "marble"],
       split="synonym", synonym="sink"),
    _c("refrigerator", "floor", ((0.6, 0.9), (0.62, 0.72), (1.7, 1.9)), "cabinet", ["metal", "plastic"],
       split="synonym", synonym="fridge"),
    _c("oven and stove", "floor", ((0.6, 0.76), (0.6, 0.65), (0.88, 0.92)), "stove", ["metal"], supports=False),
    _c("countertop", "floor", ((1.2, 2.2), (0.6, 0.65), (0.9, 0.94)), "cabinet", ["marble", "wooden"], supports=True),
    _c("washing machine", "floor", ((0.6, 0.62), (0.58, 0.62), (0.84, 0.88)), "washer", ["plastic", "metal"],
       supports=True),
    _c("laundry basket", "floor", ((0.4, 0.55), (0.35, 0.45), (0.45, 0.6)), "basket", ["wicker", "plastic"],
       anchor="center"),
    _c("trash can", "floor", ((0.3, 0.4), (0.3, 0.4), (0.45, 0.7)), "cylinder", ["metal", "plastic"],
       split="synonym", synonym="garbage bin"),
    _c("plant", "floor", ((0.4, 0.6), (0.4, 0.6), (0.8, 1.5)), "plant", ["ceramic", "wicker", "plastic"],
       split="synonym", synonym="potted plant"),
    _c("lamp", "floor", ((0.35, 0.45), (0.35, 0.45), (1.4, 1.7)), "lamp", ["metal", "fabric"]),
    _c("rug", "floor", ((1.4, 2.4), (1.0, 1.7), (0.01, 0.015)), "box", ["woollen", "fabric"], anchor="center",
       obstacle=False, split="synonym", synonym="carpet"),
    _c("fireplace", "floor", ((1.2, 1.6), (0.4, 0.5), (1.0, 1.2)), "fireplace", ["marble", "painted"],
       supports=True),
    _c("piano", "floor", ((1.4, 1.55), (0.55, 0.65), (1.1, 1.3)), "piano", ["wooden", "painted"], supports=True),
    _c("coat rack", "floor", ((0.4, 0.5), (0.4, 0.5), (1.6, 1.8)), "lamp", ["wooden", "metal"], split="unseen"),
    _c("ironing board", "floor", ((1.2, 1.4), (0.35, 0.4), (0.85, 0.95)), "table", ["metal", "fabric"],
       split="unseen"),
    _c("guitar", "floor", ((0.36, 0.4), (0.12, 0.15), (1.0, 1.05)), "guitar", ["wooden"], split="unseen"),
    # --- small objects on surfaces ----------------------------------------------------------
    _c("tv", "surface", ((0.9, 1.3), (0.06, 0.08), (0.55, 0.75)), "tv", ["plastic"], split="synonym",
       synonym="television", on=("cabinet", "dresser", "side table", "shelf", "display cabinet")),
    _c("microwave", "surface", ((0.45, 0.55), (0.35, 0.4), (0.28, 0.32)), "microwave", ["metal", "plastic"],
       on=("countertop", "kitchen cabinet")),
    _c("vase", "surface", ((0.12, 0.2), (0.12, 0.2), (0.2, 0.4)), "cylinder", ["ceramic", "glass"]),
    _c("book", "surface", ((0.15, 0.22), (0.22, 0.3), (0.03, 0.06)), "box", ["painted", "fabric"]),
    _c("cup", "surface", ((0.08, 0.1), (0.08, 0.1), (0.09, 0.11)), "cylinder", ["ceramic", "glass", "plastic"],
       on=("table", "coffee table", "desk", "countertop", "side table", "nightstand", "kitchen cabinet")),
    _c("bowl", "surface", ((0.18, 0.26), (0.18, 0.26), (0.07, 0.1)), "cylinder", ["ceramic", "glass", "wooden"],
       on=("table", "coffee table", "countertop", "kitchen cabinet")),
    _c("bottle", "surface", ((0.07, 0.09), (0.07, 0.09), (0.25, 0.32)), "cylinder", ["glass", "plastic"]),
    _c("laptop", "surface", ((0.32, 0.38), (0.22, 0.26), (0.02, 0.03)), "box", ["metal", "plastic"],
       on=("desk", "table", "coffee table")),
    _c("printer", "surface", ((0.4, 0.48), (0.35, 0.42), (0.2, 0.26)), "box", ["plastic"], on=("desk", "cabinet", "shelf")),
    _c("table lamp", "surface", ((0.25, 0.35), (0.25, 0.35), (0.4, 0.55)), "lamp", ["ceramic", "metal", "fabric"],
       on=("nightstand", "side table", "desk", "dresser")),
    _c("box", "surface", ((0.25, 0.4), (0.2, 0.35), (0.15, 0.3)), "box", ["painted", "wicker", "plastic"]),
    _c("pillow", "surface", ((0.45, 0.6), (0.3, 0.4), (0.12, 0.16)), "box", ["fabric", "velvet"],
       on=("bed", "couch", "armchair")),
    _c("teddy bear", "surface", ((0.22, 0.3), (0.18, 0.24), (0.3, 0.4)), "teddy", ["fabric"], split="unseen",
       on=("bed", "couch", "shelf", "dresser", "armchair")),
    _c("globe", "surface", ((0.28, 0.34), (0.28, 0.34), (0.38, 0.45)), "globe", ["plastic", "metal"], split="unseen",
       on=("desk", "shelf", "side table", "dresser")),
    _c("alarm clock", "surface", ((0.12, 0.16), (0.06, 0.08), (0.1, 0.14)), "box", ["plastic", "metal"],
       split="unseen", on=("nightstand", "desk", "shelf", "dresser")),
    # --- wall-mounted -------------------------------------------------------------------------
    _c("picture", "wall", ((0.5, 1.1), (0.03, 0.04), (0.4, 0.8)), "picture", ["wooden", "metal"],
       split="synonym", synonym="painting", mount_y=(1.3, 1.6)),
    _c("mirror", "wall", ((0.5, 0.9), (0.03, 0.04), (0.7, 1.0)), "mirror", ["wooden", "metal", "glass"],
       mount_y=(1.1, 1.3)),
    _c("clock", "wall", ((0.3, 0.4), (0.04, 0.05), (0.3, 0.4)), "clock", ["wooden", "metal", "plastic"],
       mount_y=(1.7, 1.9)),
    _c("towel", "wall", ((0.4, 0.6), (0.04, 0.05), (0.6, 0.8)), "towel", ["fabric"], mount_y=(0.9, 1.1)),
    _c("wall shelf", "wall", ((0.6, 1.0), (0.22, 0.26), (0.03, 0.04)), "box", ["wooden", "painted"],
       mount_y=(1.5, 1.7)),
    _c("window", "wall", ((0.8, 1.4), (0.04, 0.05), (1.0, 1.3)), "window", ["painted", "wooden"],
       mount_y=(0.85, 1.0)),
]}

# Expected counts per room type: category -> (min, max) instances (scaled by furniture_density).
ROOM_FURNITURE: dict[str, dict[str, tuple[int, int]]] = {
    "living room": {"couch": (1, 2), "armchair": (1, 2), "coffee table": (1, 1), "rug": (1, 1), "cabinet": (1, 1),
                    "plant": (1, 2), "lamp": (1, 1), "shelf": (0, 1), "side table": (1, 2), "fireplace": (0, 1),
                    "piano": (0, 1), "display cabinet": (0, 1), "guitar": (0, 1)},
    "kitchen": {"refrigerator": (1, 1), "oven and stove": (1, 1), "countertop": (1, 2), "kitchen cabinet": (1, 2),
                "trash can": (1, 1), "stool": (1, 2), "table": (0, 1), "plant": (0, 1)},
    "dining room": {"table": (1, 1), "display cabinet": (0, 1), "cabinet": (1, 1), "plant": (1, 1), "rug": (0, 1),
                    "lamp": (0, 1), "shelf": (0, 1)},
    "bedroom": {"bed": (1, 1), "nightstand": (1, 2), "wardrobe": (1, 1), "dresser": (0, 1), "chair": (0, 1),
                "rug": (0, 1), "plant": (0, 1), "lamp": (0, 1), "desk": (0, 1), "trash can": (0, 1)},
    "bathroom": {"toilet": (1, 1), "washbasin": (1, 1), "bathtub": (0, 1), "shower": (0, 1),
                 "bathroom cabinet": (1, 1), "trash can": (0, 1), "laundry basket": (0, 1)},
    "office": {"desk": (1, 1), "shelf": (1, 2), "cabinet": (1, 1), "plant": (0, 1), "lamp": (0, 1),
               "armchair": (0, 1), "trash can": (0, 1)},
    "hallway": {"bench": (0, 1), "cabinet": (0, 1), "plant": (0, 1), "coat rack": (1, 1), "shelf": (0, 1)},
    "laundry room": {"washing machine": (1, 2), "laundry basket": (1, 1), "cabinet": (1, 1), "shelf": (0, 1),
                     "ironing board": (0, 1), "trash can": (0, 1)},
}

# Wall objects that fit each room type (windows are added separately on exterior walls).
ROOM_WALL: dict[str, tuple[str, ...]] = {
    "living room": ("picture", "picture", "clock", "mirror", "wall shelf"),
    "kitchen": ("clock", "wall shelf", "picture"),
    "dining room": ("picture", "picture", "mirror", "clock"),
    "bedroom": ("picture", "mirror", "wall shelf"),
    "bathroom": ("mirror", "towel", "towel"),
    "office": ("picture", "clock", "wall shelf"),
    "hallway": ("picture", "mirror", "clock"),
    "laundry room": ("wall shelf", "towel", "clock"),
}

# floor texture per room type
ROOM_FLOOR = {"living room": "planks", "kitchen": "tile", "dining room": "planks", "bedroom": "planks",
              "bathroom": "tile", "office": "planks", "hallway": "planks", "laundry room": "tile"}
ROOM_FLOOR_COLOUR = {"planks": ((0.55, 0.38, 0.22), (0.70, 0.55, 0.36), (0.42, 0.30, 0.20)),
                     "tile": ((0.80, 0.80, 0.78), (0.62, 0.64, 0.66), (0.75, 0.70, 0.62))}
WALL_COLOURS = ((0.88, 0.86, 0.80), (0.80, 0.84, 0.86), (0.86, 0.80, 0.74), (0.78, 0.84, 0.76), (0.92, 0.92, 0.90))

# Categories that the goal generator never targets (structure is not a goal).
STRUCTURE = ("wall", "floor", "ceiling")


def query_name(category: str) -> str:
    """The word an object goal uses for ``category`` (the synonym for the synonym split)."""
    c = CATEGORIES.get(category)
    return c.synonym if c is not None and c.split == "synonym" else category


def split_of(category: str) -> str:
    c = CATEGORIES.get(category)
    return c.split if c is not None else "seen"
