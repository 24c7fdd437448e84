"""Procedural multi-modal goal sets with GOAT-Core's rules.

``scene.goals.n_episodes`` episodes x ``subtasks_per_episode`` subtasks, modalities drawn in
proportion to ``modality_weights`` (object, text, image) and balanced over the whole set:

* object: a category name (the synonym for categories of the ``synonym`` split); success near
  any instance of it, so the ground truth lists every instance of the category;
* text: one instance described as GOAT-Core's real descriptions are (:func:`describe`): its object
  word, relations to the neighbours the house holds (what it stands on, what stands on it, the wall
  object above it, the objects near it), colour / material / size words and, in a few, its room by
  type, in the shares of the real ones (``scene.goals.text``, :mod:`pipeline.world.text_stats`),
  in sentence templates held out from the sensor's training captions (:data:`TEXT_TEMPLATES`); a
  marked share (``paraphrase``) names the attributes by held-out synonyms (docs/world.md).
  Ground truth: every reachable instance of the category that fits every fact the text names;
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

from dataclasses import dataclass, field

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
# The sensor's captions (pipeline/perception/config.py TinyVLMTrainConfig.templates) are five fixed templates
# over (category, colour, material, room) with no relation and no size word. Text goals are written like
# GOAT-Core's real descriptions (docs/evaluation.md "Text goals"): other sentence templates, relations to
# neighbouring objects, the room by its type (never its index) in a few, colour / material / size words in
# the shares the real ones show (SceneConfig.goals.text). A marked share (``paraphrase``) names the
# attributes by held-out synonyms no caption uses (tests/perception/test_heldout_vocabulary.py checks both
# families against each other, tests/world/test_text_stats.py the shares against the real ones).
TEXT_TEMPLATES: tuple[str, ...] = (
    "{A_np} {verb} {rel}{room}.{second}",
    "{np} that is {verb} {rel}{room}.{second}",
    "{name} {verb} {rel}{room}. the {name} is {pred}.{second}",
    "{A_np}, {rel}{room}.{second}",
    "look for the {np} that is {verb} {rel}{room}.{second}",
)
SECOND_TEMPLATES: tuple[str, ...] = (" it is also {rel}.", " look for it {rel}.", " the {name} is {verb} {rel}.")
HOLDING_SECOND = " there is a {other} on it."   # a second sentence about what stands on the target
VERBS: tuple[str, ...] = ("located", "positioned", "placed", "situated")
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
# relation kind -> phrasings ({other}: the neighbour's object word); "near" takes a list of neighbours
RELATION_PHRASES: dict[str, tuple[str, ...]] = {
    "on": ("on the {other}", "on top of the {other}"),
    "holding": ("with a {other} on it", "with a {other} on top"),
    "below": ("below the {other}", "beneath the {other}", "under the {other}"),
    "above": ("above the {other}", "over the {other}"),
    "near": ("near the {other}", "next to the {other}", "beside the {other}", "close to the {other}"),
    "closest": ("closest to the {other}",),
}
TEXT_RNG_STREAM = 38      # the wording's own random stream (keyed with the goal seed and the instance id)
ABOVE_OVERLAP_M = 0.3     # a wall object is above a floor object when their footprints come this close


def _word(table: dict[str, str], word: str, what: str) -> str:
    if word not in table:
        raise UserError(f"goal text: no held-out synonym for the {what} {word!r}; add it to "
                        f"pipeline/world/goals.py {what.upper()}_WORDS")
    return table[word]


def room_type(house: House, inst: Instance) -> str:
    """The type of the instance's room ("bedroom" for "bedroom 2")."""
    for r in house.rooms:
        if r.name == inst.room:
            return r.type
    return inst.room.rstrip("0123456789 ")


def _gap(a: Instance, b: Instance) -> float:
    """Ground-plane distance between two instances' boxes (0 when they overlap), metres."""
    dx = max(a.box_min[0] - b.box_max[0], b.box_min[0] - a.box_max[0], 0.0)
    dz = max(a.box_min[2] - b.box_max[2], b.box_min[2] - a.box_max[2], 0.0)
    return float(np.hypot(dx, dz))


def neighbourhood(inst: Instance, house: House, near_m: float, far_m: float) -> list[tuple[str, str, float]]:
    """Relation facts of ``inst`` the house holds, as (kind, other category, radius m): what it stands on
    (``on``), what stands on it (``holding``), wall objects above a floor object (``below``) / the floor
    object under a wall object (``above``), and objects of other categories within ``near_m`` (``near``,
    nearest first) or, when none, the nearest one within ``far_m`` (``closest``). Structure never counts."""
    out: list[tuple[str, str, float]] = []
    if inst.support_id >= 0:
        out.append(("on", house.instances[inst.support_id].category, 0.0))
    others = [o for o in house.instances if not o.is_structure and o.instance_id != inst.instance_id]
    out += [("holding", c, 0.0) for c in sorted({o.category for o in others if o.support_id == inst.instance_id})]
    related = {inst.support_id} | {o.instance_id for o in others if o.support_id == inst.instance_id}
    for o in others:
        if o.instance_id in related or _gap(inst, o) > ABOVE_OVERLAP_M:
            continue
        if inst.place == "floor" and o.place == "wall" and o.box_min[1] > inst.box_max[1]:
            out.append(("below", o.category, 0.0))
            related.add(o.instance_id)
        elif inst.place == "wall" and o.place == "floor" and inst.box_min[1] > o.box_max[1]:
            out.append(("above", o.category, 0.0))
            related.add(o.instance_id)
    named = {c for _, c, _ in out}          # a neighbour named by one relation is not repeated as "near"
    cand = sorted(((_gap(inst, o), o.category) for o in others if o.place != "surface" and o.category != inst.category
                   and o.instance_id not in related and o.category not in named), key=lambda t: t[0])
    near, seen = [], set()
    for d, c in cand:
        if d <= near_m and c not in seen:
            near.append(("near", c, float(near_m)))
            seen.add(c)
    if near:
        out += near
    elif cand and cand[0][0] <= far_m:
        out.append(("closest", cand[0][1], float(far_m)))
    return out


def relation_holds(o: Instance, house: House, kind: str, other: str, radius: float) -> bool:
    """Whether the relation (kind, other category, radius) of :func:`neighbourhood` holds for ``o``."""
    if kind in ("on", "holding", "below", "above"):
        return any(k == kind and c == other for k, c, _ in neighbourhood(o, house, 0.0, 0.0))
    return any(not x.is_structure and x.instance_id != o.instance_id and x.category == other
               and _gap(o, x) <= radius for x in house.instances)


@dataclass
class TextGoal:
    """One procedural description and the facts it names (what its ground truth must match)."""

    text: str
    paraphrase: bool                    # attributes named by their held-out synonyms
    colour: str = ""                    # catalogue values named ("" = not named)
    material: str = ""
    size: str = ""
    room_type: str = ""
    relations: list = field(default_factory=list)   # [(kind, other category, radius m)]
    template: int = -1                  # index into TEXT_TEMPLATES

    def matches(self, o: Instance, inst: Instance, house: House) -> bool:
        """Whether instance ``o`` fits every fact named (same category as the target ``inst``)."""
        if o.category != inst.category or o.is_structure:
            return False
        if (self.colour and o.colour != self.colour) or (self.material and o.material != self.material) \
                or (self.size and o.size != self.size) or (self.room_type and room_type(house, o) != self.room_type):
            return False
        return all(relation_holds(o, house, k, c, r) for k, c, r in self.relations)


def _article(np_words: str) -> str:
    return ("an " if np_words[:1].lower() in "aeiou" else "a ") + np_words


def _join(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _relation_text(rels: list[tuple[str, str, float]], rng: np.random.Generator) -> str:
    kind = rels[0][0]
    names = [cat.query_name(c) for _, c, _ in rels]
    phr = RELATION_PHRASES[kind][int(rng.integers(len(RELATION_PHRASES[kind])))]
    if kind == "near" and len(names) > 1:
        return phr.format(other=_join([names[0]] + [f"the {n}" for n in names[1:]]))
    return phr.format(other=names[0])


def describe(inst: Instance, house: House, near_m: float, phrasing_seed: int = 0, text_cfg=None) -> TextGoal:
    """A description of one instance in the evaluation family (:data:`TEXT_TEMPLATES`): its object word
    (:func:`pipeline.world.catalogue.query_name`, always named), colour / material / size words with the
    probabilities of ``text_cfg`` (:class:`pipeline.world.config.TextGoalConfig`), one or two relations to
    neighbours the house holds (:func:`neighbourhood`) and, in a few, its room by type. A
    ``paraphrase_share`` of the instances is written with the held-out attribute synonyms (and names at
    least one attribute). Every choice is drawn from a generator keyed by (``phrasing_seed``, instance id),
    so one instance always reads the same and the goal draws' random stream is untouched."""
    from pipeline.world.config import TextGoalConfig

    tc = text_cfg if text_cfg is not None else TextGoalConfig()
    name = cat.query_name(inst.category)
    rng = np.random.default_rng([int(phrasing_seed), TEXT_RNG_STREAM, int(inst.instance_id)])
    para = bool(rng.random() < float(tc.paraphrase_share))
    g = TextGoal("", para)
    g.colour = inst.colour if rng.random() < float(tc.p_colour) else ""
    g.material = inst.material if rng.random() < float(tc.p_material) else ""
    g.size = inst.size if inst.size and rng.random() < float(tc.p_size) else ""
    if para and not (g.colour or g.material or g.size):
        g.colour = inst.colour
    g.room_type = room_type(house, inst) if rng.random() < float(tc.p_room) else ""
    facts = neighbourhood(inst, house, near_m, float(tc.far_m))
    # first relation: one fact (a "near" fact takes up to max_neighbours neighbours); second: another kind
    groups: list[list] = []
    near = [f for f in facts if f[0] == "near"]
    for k in ("on", "holding", "below", "above", "closest"):
        groups += [[f] for f in facts if f[0] == k]
    if near:
        n = min(int(rng.integers(2, int(tc.max_neighbours) + 1)), len(near))
        groups.append(near[:n])
    order = [groups[i] for i in rng.permutation(len(groups))]
    if len(order) > 1 and order[0][0][0] == "holding":      # "with a cup on it" reads as a second sentence
        order[0], order[1] = order[1], order[0]
    first = order[0] if order else []
    second = order[1] if len(order) > 1 and rng.random() < float(tc.p_second) else []
    g.relations = list(first) + list(second)
    words = {"size": g.size, "colour": g.colour, "material": g.material}
    if para:
        words = {"size": _word(SIZE_WORDS, g.size, "size") if g.size else "",
                 "colour": _word(COLOUR_WORDS, g.colour, "colour") if g.colour else "",
                 "material": _word(MATERIAL_WORDS, g.material, "material") if g.material else ""}
    adj = [w for w in (words["size"], words["colour"], words["material"]) if w]
    np_words = " ".join(adj + [name])
    rel = _relation_text(first, rng) if first else "in the house"
    room = f" in the {g.room_type}" if g.room_type else ""
    sec = ""
    verb = VERBS[int(rng.integers(len(VERBS)))]
    if second and second[0][0] == "holding":
        sec = HOLDING_SECOND.format(other=cat.query_name(second[0][1]))
    elif second:
        st = SECOND_TEMPLATES[int(rng.integers(len(SECOND_TEMPLATES)))]
        sec = st.format(rel=_relation_text(second, rng), name=name, verb=verb)
    tpls = [i for i, t in enumerate(TEXT_TEMPLATES) if adj or "{pred}" not in t]
    g.template = tpls[int(rng.integers(len(tpls)))]
    tpl = TEXT_TEMPLATES[g.template]
    a_np = _article(np_words)
    text = tpl.format(A_np=a_np[:1].upper() + a_np[1:], np=np_words, name=name, verb=verb,
                      rel=rel, room=room, pred=_join(adj) if adj else "", second=sec)
    g.text = " ".join(text.split()).replace(" ,", ",")
    return g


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
                   "image_index": -1, "scorable": True, "note": "", "paraphrase": False}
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
                        tg = describe(inst, house, g.near_m, int(scene.seed) + int(g.seed_offset), g.text)
                        text = tg.text
                        # the described instance first, then every other one that fits the description
                        same = [inst] + [o for o in by_cat[inst.category] if o.instance_id != inst.instance_id
                                         and tg.matches(o, inst, house)]
                        ids = [o.instance_id for o in same]
                        if not allow_dup and (text, tuple(sorted(ids))) in seen:
                            tried.add(inst.instance_id)
                            continue
                        row.update(query=text, positions=[o.center.tolist() for o in same], instance_ids=ids,
                                   paraphrase=tg.paraphrase)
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
