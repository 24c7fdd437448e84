"""Procedural multi-modal goal sets with GOAT-Core's rules.

``scene.goals.n_episodes`` episodes x ``subtasks_per_episode`` subtasks, modalities drawn in
proportion to ``modality_weights`` (object, text, image) and balanced over the whole set:

* object: a category name (the synonym for categories of the ``synonym`` split); success near
  any instance of it, so the ground truth lists every instance of the category;
* text: one instance described by size, colour, material, a relation (on / next to another
  object) and its room, written in the evaluation family held out from the sensor's training
  captions (:data:`TEXT_TEMPLATES`, attribute synonyms, relation phrasings; docs/world.md);
  ground truth: every instance matching that description (normally one);
* image: (query = the category name, as GOAT-Core's label.txt) a view of one instance rendered with the goal camera (``scene.goals.camera``) from a
  navigable viewpoint 1-2.5 m from the instance (ground plane), looking at its centre; the
  target covers at least ``image_min_pixels_frac`` of the picture. Ground truth: that instance.

Only instances with a navigable cell within 1 m of their footprint are targets; structure
(wall / floor / ceiling) and windows never are. Positions are box centres (Habitat world).

De-duplication: within one house no two subtasks share the same (query text, target instance set),
across episodes too; a draw that repeats an earlier goal is redrawn. Only when a modality's pool
is exhausted (tiny houses: fewer categories than object subtasks) is a repeat kept, with
``note = "duplicate"``; :func:`duplicate_count` counts them.
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from pipeline.camera import look_at
from pipeline.errors import UserError
from pipeline.world import catalogue as cat
from pipeline.world.config import SceneConfig
from pipeline.world.house import House, Instance
from pipeline.world.render import Renderer, camera_intrinsics

MODALITIES = ("object", "text", "image")
NOT_TARGETS = ("window", "wall", "floor", "ceiling")
AGENT_RADIUS_M = 0.17
REACH_M = 1.0


def _reachable(house: House, nav: np.ndarray, inst: Instance) -> bool:
    lo, hi = inst.box_min, inst.box_max
    sl = house.grid.rect_slices(lo[0] - REACH_M, lo[2] - REACH_M, hi[0] + REACH_M, hi[2] + REACH_M)
    return bool(nav[sl].any())


# --- the evaluation (dev/test) text-goal family, held out from tinyvlm's training captions ---------
# The sensor's captions (pipeline/perception/config.py TinyVLMTrainConfig.templates) use the catalogue's
# colour and material words, no size word, no relation, and five fixed templates. Text goals are written
# with none of those: other templates, a synonym for every attribute word and relation phrasings no
# caption uses (tests/perception/test_heldout_vocabulary.py checks both families against each other).
TEXT_TEMPLATES: tuple[str, ...] = (
    "find the {size} {colour} {name} made of {material}{rel}, located in the {room}",
    "the {room} has a {size} {material} {name} coloured {colour}{rel}",
    "I am looking for a {size} {name}, {colour} and {material}{rel}, inside the {room}",
    "go to the {size} {colour} {material} {name}{rel} within the {room}",
)
COLOUR_WORDS: dict[str, str] = {
    "red": "crimson", "blue": "azure", "green": "emerald", "yellow": "mustard", "white": "snowy",
    "black": "ebony", "grey": "slate", "brown": "chestnut", "beige": "sandy", "orange": "tangerine",
    "pink": "rose", "purple": "violet", "teal": "turquoise", "navy": "indigo", "cream": "ivory",
    "dark brown": "walnut", "light brown": "tan", "silver": "chrome",
}
MATERIAL_WORDS: dict[str, str] = {
    "wooden": "timber", "leather": "hide", "fabric": "cloth", "velvet": "plush", "metal": "steel",
    "plastic": "acrylic", "ceramic": "porcelain", "glass": "crystal", "marble": "stone", "wicker": "rattan",
    "woollen": "knitted", "painted": "lacquered",
}
SIZE_WORDS: dict[str, str] = {"small": "little", "large": "big", "": ""}
RELATION_PHRASES: dict[str, tuple[str, ...]] = {
    "on": ("resting on the {other}", "on top of the {other}"),
    "next to": ("beside the {other}", "close to the {other}"),
}


def _word(table: dict[str, str], word: str, what: str) -> str:
    if word not in table:
        raise UserError(f"goal text: no held-out synonym for the {what} {word!r}; add it to "
                        f"pipeline/world/goals.py {what.upper()}_WORDS")
    return table[word]


def describe(inst: Instance, house: House, near_m: float, phrasing_seed: int = 0) -> str:
    """Human text of one instance in the evaluation family (:data:`TEXT_TEMPLATES`): size, colour and
    material by their held-out synonyms, a relation (on / next to another object) and its room.
    The template and relation phrasing are drawn from a generator keyed by (``phrasing_seed``,
    instance id), so one instance always reads the same and the goal draws' random stream is untouched."""
    name = cat.query_name(inst.category)
    rng = np.random.default_rng([int(phrasing_seed), 22, int(inst.instance_id)])
    tpl = TEXT_TEMPLATES[int(rng.integers(len(TEXT_TEMPLATES)))]
    rel_i = int(rng.integers(2))
    rel = ""
    if inst.support_id >= 0:
        other = cat.query_name(house.instances[inst.support_id].category)
        rel = " " + RELATION_PHRASES["on"][rel_i].format(other=other)
    else:
        best, best_d = None, near_m
        c = inst.center
        for o in house.instances:
            if o.is_structure or o.instance_id == inst.instance_id or o.place == "surface" or o.category == inst.category:
                continue
            lo, hi = o.box_min, o.box_max
            dx = max(lo[0] - c[0], 0, c[0] - hi[0])
            dz = max(lo[2] - c[2], 0, c[2] - hi[2])
            d = float(np.hypot(dx, dz))
            if d < best_d:
                best, best_d = o, d
        if best is not None:
            rel = " " + RELATION_PHRASES["next to"][rel_i].format(other=cat.query_name(best.category))
    text = tpl.format(size=_word(SIZE_WORDS, inst.size, "size"), colour=_word(COLOUR_WORDS, inst.colour, "colour"),
                      material=_word(MATERIAL_WORDS, inst.material, "material"), name=name, rel=rel, room=inst.room)
    return " ".join(text.split()).replace(" ,", ",")


def _modality_plan(cfg, rng: np.random.Generator) -> list[list[str]]:
    w = np.asarray(cfg.modality_weights, float)
    if len(w) != 3 or (w < 0).any() or w.sum() <= 0:
        raise UserError(f"scene.goals.modality_weights={list(w)}: need three non-negative weights (object, text, image)")
    total = cfg.n_episodes * cfg.subtasks_per_episode
    exact = w / w.sum() * total
    counts = np.floor(exact).astype(int)
    for i in np.argsort(-(exact - counts))[: total - counts.sum()]:
        counts[i] += 1
    pool = [m for m, c in zip(MODALITIES, counts) for _ in range(c)]
    pool = [pool[i] for i in rng.permutation(len(pool))]
    s = cfg.subtasks_per_episode
    return [pool[e * s:(e + 1) * s] for e in range(cfg.n_episodes)]


def find_viewpoint(house: House, renderer: Renderer, nav: np.ndarray, inst: Instance, scene: SceneConfig,
                   rng: np.random.Generator):
    """(c2w, frame) of a goal image of ``inst`` or None when no viewpoint qualifies."""
    g = scene.goals
    cam = g.camera
    intr = camera_intrinsics(cam)
    c = inst.center
    lo, hi = g.image_dist_min_m, g.image_dist_max_m
    sl = house.grid.rect_slices(c[0] - hi, c[2] - hi, c[0] + hi, c[2] + hi)
    rows, cols = np.nonzero(nav[sl])
    rows, cols = rows + sl[0].start, cols + sl[1].start
    x, z = house.grid.to_world(rows, cols)
    d = np.hypot(x - c[0], z - c[2])
    ok = (d >= lo) & (d <= hi)
    x, z = x[ok], z[ok]
    if len(x) == 0:
        return None
    order = rng.permutation(len(x))[: g.image_tries]
    for i in order:
        eye = np.array([x[i], house.floor_y + cam.height_m, z[i]])
        dirv = c - eye
        hit = renderer.cast(eye[None], dirv[None])
        if not np.isfinite(hit["t"][0]) or renderer.tri_instance[hit["prim"][0]] != inst.instance_id:
            continue  # centre occluded
        c2w = look_at(eye, c)
        fr = renderer.render(c2w, intr, (cam.depth_min, cam.depth_max))
        frac = float((fr.instance == inst.instance_id).mean())
        if frac >= g.image_min_pixels_frac:
            return c2w, fr
    return None


def goal_key(row: dict) -> tuple:
    """(query, sorted target instance ids): two subtasks with the same key ask the same thing."""
    return str(row["query"]), tuple(sorted(int(i) for i in row["instance_ids"]))


def duplicate_count(rows: list[dict]) -> int:
    """Subtasks whose :func:`goal_key` repeats an earlier subtask's."""
    keys = [goal_key(r) for r in rows]
    return len(keys) - len(set(keys))


def generate_goals(house: House, scene: SceneConfig, progress: bool = True) -> tuple[list[dict], dict]:
    """Goal rows (``goals.parquet`` schema, see :mod:`pipeline.world.tables`) and goal images
    {rgb [G, H, W, 3] u8, depth [G, H, W] f16, instance [G, H, W] i32, c2w [G, 4, 4] f64}."""
    g = scene.goals
    rng = np.random.default_rng(int(scene.seed) + int(g.seed_offset))
    nav = house.navigable(AGENT_RADIUS_M)
    renderer = Renderer.from_house(house)
    targets = [i for i in house.instances if not i.is_structure and i.category not in NOT_TARGETS
               and _reachable(house, nav, i)]
    by_cat: dict[str, list[Instance]] = {}
    for i in targets:
        by_cat.setdefault(i.category, []).append(i)
    categories = sorted(by_cat)
    plan = _modality_plan(g, rng)
    rows: list[dict] = []
    imgs = {"rgb": [], "depth": [], "instance": [], "c2w": []}
    no_view: set[int] = set()
    seen: set[tuple] = set()                 # goal_key of every subtask drawn so far (whole house)
    bar = tqdm(total=sum(len(p) for p in plan), desc="goals", disable=not progress, leave=False)
    for ep, mods in enumerate(plan):
        used_cats: set[str] = set()
        used_inst: set[int] = set()
        for sub, mod in enumerate(mods):
            row = {"goal_id": f"e{ep}_s{sub:02d}", "episode": ep, "subtask": sub, "modality": mod,
                   "image_index": -1, "scorable": True, "note": ""}
            if mod == "object":
                def obj_key(c):
                    return cat.query_name(c), tuple(sorted(i.instance_id for i in by_cat[c]))
                fresh = [c for c in categories if obj_key(c) not in seen]
                free = [c for c in fresh if c not in used_cats] or fresh or categories
                c = free[int(rng.integers(len(free)))]
                insts = by_cat[c]
                row.update(query=cat.query_name(c), category=c, positions=[i.center.tolist() for i in insts],
                           instance_ids=[i.instance_id for i in insts], split=cat.split_of(c))
                used_cats.add(c)
            else:
                pool = [i for i in targets if i.instance_id not in used_inst and i.instance_id not in no_view]
                if mod == "image":
                    pool = [i for i in pool if float(np.max(i.box_max - i.box_min)) >= 0.15
                            and (i.category, (i.instance_id,)) not in seen]
                pool = pool or [i for i in targets if i.instance_id not in no_view] or targets
                tried: set[int] = set()       # instances whose draw repeated an earlier goal
                while True:
                    fresh = [i for i in pool if i.instance_id not in tried]
                    allow_dup = not fresh
                    inst = (fresh or pool)[int(rng.integers(len(fresh or pool)))]
                    if mod == "text":
                        text = describe(inst, house, g.near_m, int(scene.seed) + int(g.seed_offset))
                        same = [o for o in by_cat[inst.category] if o.colour == inst.colour and
                                o.material == inst.material and o.size == inst.size and o.room == inst.room]
                        ids = [o.instance_id for o in same]
                        if not allow_dup and (text, tuple(sorted(ids))) in seen:
                            tried.add(inst.instance_id)
                            continue
                        row.update(query=text, positions=[o.center.tolist() for o in same], instance_ids=ids)
                        break
                    if not allow_dup and (inst.category, (inst.instance_id,)) in seen:
                        tried.add(inst.instance_id)
                        continue
                    view = find_viewpoint(house, renderer, nav, inst, scene, rng)
                    if view is not None:
                        c2w, fr = view
                        row.update(query=inst.category, positions=[inst.center.tolist()],
                                   instance_ids=[inst.instance_id], image_index=len(imgs["rgb"]))
                        imgs["rgb"].append(fr.rgb)
                        imgs["depth"].append(fr.depth.astype(np.float16))
                        imgs["instance"].append(fr.instance)
                        imgs["c2w"].append(c2w)
                        break
                    no_view.add(inst.instance_id)
                    pool = ([i for i in pool if i.instance_id not in no_view]
                            or [i for i in targets if i.instance_id not in no_view])
                    if not pool:
                        raise UserError(f"scene seed {scene.seed}: no instance admits a goal-image viewpoint "
                                        f"{g.image_dist_min_m}-{g.image_dist_max_m} m away; widen "
                                        f"scene.goals.image_dist_* or lower image_min_pixels_frac")
                row.update(category=inst.category, split=cat.split_of(inst.category))
                used_inst.add(inst.instance_id)
            key = goal_key(row)
            if key in seen:
                row["note"] = "duplicate"
            seen.add(key)
            rows.append(row)
            bar.update(1)
    bar.close()
    intr = camera_intrinsics(g.camera)
    if imgs["rgb"]:
        arrays = {"rgb": np.stack(imgs["rgb"]), "depth": np.stack(imgs["depth"]),
                  "instance": np.stack(imgs["instance"]), "c2w": np.stack(imgs["c2w"])}
    else:
        H, W = intr.height, intr.width
        arrays = {"rgb": np.zeros((0, H, W, 3), np.uint8), "depth": np.zeros((0, H, W), np.float16),
                  "instance": np.zeros((0, H, W), np.int32), "c2w": np.zeros((0, 4, 4))}
    return rows, arrays
