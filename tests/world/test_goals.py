"""Procedural goal sets: GOAT-Core rules, ground truth, goal images, determinism."""

import re

import numpy as np
import pytest

from pipeline.camera import project
from pipeline.world import catalogue as cat
from pipeline.world import goals as G
from pipeline.world.goals import generate_goals
from pipeline.world.house import generate_house
from pipeline.world.render import camera_intrinsics
from pipeline.world.tables import goals_table

from .conftest import tiny_scene


@pytest.fixture(scope="module")
def tiny_goals():
    sc = tiny_scene()
    house = generate_house(sc)
    rows, imgs = generate_goals(house, sc, progress=False)
    return sc, house, rows, imgs


def test_three_episodes_of_twenty_balanced_modalities(tiny_goals):
    sc, house, rows, imgs = tiny_goals
    assert len(rows) == 60
    assert sorted({r["episode"] for r in rows}) == [0, 1, 2]
    assert all(sorted(r["subtask"] for r in rows if r["episode"] == e) == list(range(20)) for e in range(3))
    counts = {m: sum(r["modality"] == m for r in rows) for m in ("object", "text", "image")}
    assert counts == {"object": 20, "text": 20, "image": 20}
    assert len({r["goal_id"] for r in rows}) == 60
    t = goals_table(rows)
    assert t.schema.field("positions").type.value_type.list_size == 3


def test_ground_truth_matches_instances(tiny_goals):
    sc, house, rows, imgs = tiny_goals
    inst = {i.instance_id: i for i in house.instances}
    for r in rows:
        assert r["instance_ids"], r
        for iid, p in zip(r["instance_ids"], r["positions"]):
            np.testing.assert_allclose(p, inst[iid].center)
            assert inst[iid].category == r["category"] and not inst[iid].is_structure
        if r["modality"] == "object":
            # every instance of the category, queried by the split's word
            all_ids = sorted(i.instance_id for i in house.instances if i.category == r["category"])
            assert sorted(r["instance_ids"]) == [i for i in all_ids if i in r["instance_ids"]]
            assert len(r["query"].split()) <= 3 and r["query"] == cat.query_name(r["category"])
        if r["modality"] == "text":
            assert len(r["query"].split()) > 3
            # the object word is always named; a room only by its type, never with the house's index
            assert re.search(rf"\b{re.escape(cat.query_name(r['category']))}\b", r["query"]), r["query"]
            assert not re.search(r"\b(room|kitchen|bedroom|bathroom|office|hallway) \d", r["query"]), r["query"]
        assert r["split"] == cat.split_of(r["category"])


def test_goal_images_show_the_target_from_1_to_2_5_m(tiny_goals):
    sc, house, rows, imgs = tiny_goals
    intr = camera_intrinsics(sc.goals.camera)
    img_rows = [r for r in rows if r["modality"] == "image"]
    assert imgs["rgb"].shape == (len(img_rows), intr.height, intr.width, 3)
    assert imgs["instance"].shape[0] == imgs["depth"].shape[0] == imgs["c2w"].shape[0] == len(img_rows)
    inst = {i.instance_id: i for i in house.instances}
    for r in img_rows:
        k = r["image_index"]
        iid = r["instance_ids"][0]
        frac = (imgs["instance"][k] == iid).mean()
        assert frac >= sc.goals.image_min_pixels_frac
        c2w = imgs["c2w"][k]
        c = inst[iid].center
        d = np.hypot(c2w[0, 3] - c[0], c2w[2, 3] - c[2])
        assert sc.goals.image_dist_min_m - 1e-6 <= d <= sc.goals.image_dist_max_m + 1e-6
        np.testing.assert_allclose(c2w[1, 3], sc.goals.camera.height_m)
        uv, z = project(c[None], intr, c2w)                   # the camera looks at the centre
        np.testing.assert_allclose(uv[0], [intr.cx, intr.cy], atol=1e-6)


def test_same_seed_same_goals():
    sc = tiny_scene()
    sc.goals.n_episodes = 1
    r1, i1 = generate_goals(generate_house(sc), sc, progress=False)
    r2, i2 = generate_goals(generate_house(sc), sc, progress=False)
    assert r1 == r2
    np.testing.assert_array_equal(i1["rgb"], i2["rgb"])
    sc3 = tiny_scene()
    sc3.goals.n_episodes = 1
    sc3.goals.seed_offset = 7
    r3, _ = generate_goals(generate_house(sc3), sc3, progress=False)
    assert [r["query"] for r in r3] != [r["query"] for r in r1]


def test_modality_weights_set_the_mix_and_bad_weights_are_user_errors():
    from pipeline.errors import UserError
    from pipeline.world.goals import _modality_plan

    sc = tiny_scene()
    sc.goals.modality_weights = [1.0, 0.0, 1.0]
    plan = _modality_plan(sc.goals, np.random.default_rng(0))
    flat = [m for ep in plan for m in ep]
    assert len(plan) == 3 and all(len(p) == 20 for p in plan)
    assert flat.count("object") == 30 and flat.count("image") == 30 and "text" not in flat
    sc.goals.modality_weights = [1.0, -1.0, 0.0]
    with pytest.raises(UserError, match="modality_weights"):
        _modality_plan(sc.goals, np.random.default_rng(0))


def test_goal_key_and_duplicate_count_by_hand():
    from pipeline.world.goals import duplicate_count, goal_key

    a = {"query": "chair", "instance_ids": [3, 1]}
    b = {"query": "chair", "instance_ids": [1, 3]}      # same targets, other order: the same goal
    c = {"query": "chair", "instance_ids": [1]}         # same words, other targets: a different goal
    assert goal_key(a) == goal_key(b) == ("chair", (1, 3))
    assert duplicate_count([a, b, c]) == 1 and duplicate_count([a, c]) == 0


@pytest.fixture(scope="module")
def five_room_goals():
    sc = tiny_scene(seed=3)
    sc.n_rooms, sc.area_m2, sc.aspect_max = 5, 143.0, 1.6      # an eval-house size (5 x 28.6 m^2), low resolution
    house = generate_house(sc)
    rows, _ = generate_goals(house, sc, progress=False)
    return house, rows


def test_no_two_subtasks_of_a_house_share_query_and_targets(five_room_goals):
    from pipeline.world.goals import duplicate_count, goal_key

    house, rows = five_room_goals
    assert len(rows) == 60
    assert {m: sum(r["modality"] == m for r in rows) for m in ("object", "text", "image")} == \
        {"object": 20, "text": 20, "image": 20}
    assert duplicate_count(rows) == 0 and len({goal_key(r) for r in rows}) == 60
    assert not any(r["note"] == "duplicate" for r in rows)
    # object goals do not repeat a category across episodes (GOAT-Core resets them per episode)
    objs = [r["category"] for r in rows if r["modality"] == "object"]
    assert len(set(objs)) == len(objs)


def test_repeats_only_when_the_pool_is_exhausted(tiny_goals):
    from pipeline.world.goals import duplicate_count

    sc, house, rows, imgs = tiny_goals
    dup = [r for r in rows if r["note"] == "duplicate"]
    assert len(dup) == duplicate_count(rows)
    objs = [r for r in rows if r["modality"] == "object"]
    n_categories = len({r["category"] for r in rows})          # categories that can be targets (lower bound)
    distinct = len({r["category"] for r in objs})
    # every object goal before the first repeat asks a new category; repeats start only once all are used
    first_dup = next((i for i, r in enumerate(objs) if r["note"] == "duplicate"), len(objs))
    assert len({r["category"] for r in objs[:first_dup]}) == first_dup
    assert first_dup == len(objs) or distinct >= min(n_categories, first_dup)
    # text goals are per instance: in the tiny house there are enough instances for 20 distinct ones
    assert not any(r["note"] == "duplicate" for r in rows if r["modality"] == "text")


def test_text_goals_are_written_in_the_goal_family(tiny_goals):
    sc, house, rows, imgs = tiny_goals
    pats = []
    for t in G.TEXT_TEMPLATES:
        p = re.escape(t)
        for k, v in (("A_np", "[A-Z][^.,]*"), ("np", "[^.,]+"), ("name", "[^.,]+"), ("verb", "|".join(G.VERBS)),
                     ("rel", "[^.]+"), ("room", "( in the [a-z ]+)?"), ("pred", "[^.]+"), ("second", "( [^.]+\\.)?")):
            p = p.replace(re.escape("{" + k + "}"), f"({v})")
        pats.append(re.compile("^" + p + "$"))
    inst = {i.instance_id: i for i in house.instances}
    used = set()
    for r in (r for r in rows if r["modality"] == "text"):
        tg = G.describe(inst[r["instance_ids"][0]], house, sc.goals.near_m, int(sc.seed) + int(sc.goals.seed_offset),
                        sc.goals.text)
        assert pats[tg.template].match(r["query"]), (G.TEXT_TEMPLATES[tg.template], r["query"])
        used.add(tg.template)
    assert len(used) >= 2   # several templates used


def test_text_goal_ground_truth_fits_every_named_fact(tiny_goals):
    """Each text goal's instances are exactly the reachable instances of its category that fit what the
    description names (colour, material, size, room type, relations), recomputed from the house."""
    sc, house, rows, _ = tiny_goals
    inst = {i.instance_id: i for i in house.instances}
    checked = 0
    for r in (r for r in rows if r["modality"] == "text"):
        target = inst[r["instance_ids"][0]]
        tg = G.describe(target, house, sc.goals.near_m, int(sc.seed) + int(sc.goals.seed_offset), sc.goals.text)
        assert tg.text == r["query"] and tg.paraphrase == r["paraphrase"]
        for iid in r["instance_ids"]:
            o = inst[iid]
            assert o.category == target.category
            assert not tg.colour or o.colour == tg.colour
            assert not tg.material or o.material == tg.material
            assert not tg.size or o.size == tg.size
            assert not tg.room_type or G.room_type(house, o) == tg.room_type
        # a same-category instance left out breaks one named fact
        for o in house.instances:
            if o.category == target.category and o.instance_id not in r["instance_ids"]:
                assert not tg.matches(o, target, house) or not G._reachable(house, house.navigable(G.AGENT_RADIUS_M), o)
        checked += 1
    assert checked == 20


def test_neighbourhood_by_hand():
    """A vase on a table, a chair 0.3 m from the table, a picture above it: the facts the house holds."""
    from pipeline.world.geometry import Part
    from pipeline.world.house import Instance

    def box(i, category, lo, hi, place="floor", support=-1):
        p = Part("box", np.array(lo, float), np.array(hi, float), np.zeros(3), 0)
        return Instance(i, category, "kitchen", "white", "wooden", "", np.zeros(3), "seen", False, [p], place, support)

    table = box(0, "table", [0, 0, 0], [1.2, 0.75, 0.8])
    vase = box(1, "vase", [0.5, 0.75, 0.3], [0.65, 1.0, 0.45], place="surface", support=0)
    chair = box(2, "chair", [1.5, 0, 0], [1.9, 0.9, 0.4])
    picture = box(3, "picture", [0.2, 1.4, 0.0], [1.0, 1.9, 0.03], place="wall")
    far = box(4, "bed", [6, 0, 6], [7, 1, 8])

    class H:
        instances = [table, vase, chair, picture, far]

    f = G.neighbourhood(table, H, near_m=1.0, far_m=3.0)
    assert ("holding", "vase", 0.0) in f and ("below", "picture", 0.0) in f and ("near", "chair", 1.0) in f
    assert not any(c == "bed" for _, c, _ in f)                       # 5 m away
    assert not any(k == "near" and c in ("vase", "picture") for k, c, _ in f)   # named once, by its relation
    assert G.neighbourhood(vase, H, 1.0, 3.0)[0] == ("on", "table", 0.0)
    assert ("above", "table", 0.0) in G.neighbourhood(picture, H, 1.0, 3.0)
    assert G.neighbourhood(far, H, 1.0, 3.0) == []                   # nothing within 3 m
    assert G.relation_holds(chair, H, "near", "table", 1.0) and not G.relation_holds(chair, H, "near", "bed", 1.0)
