"""Procedural houses: sizes, rooms, catalogue coverage, determinism, connectivity."""

import numpy as np
import pandas as pd
import pytest
from scipy import ndimage

from pipeline.errors import UserError
from pipeline.world import catalogue as cat
from pipeline.world.config import SceneConfig
from pipeline.world.house import generate_house

from .conftest import tiny_scene


@pytest.fixture(scope="module")
def demo_house():
    return generate_house(SceneConfig())


def test_demo_house_is_goat_core_like(demo_house):
    h = demo_house
    assert 5 <= len(h.rooms) <= 9
    assert 120 <= h.floor_area <= 300
    df = h.instances_table()
    objs = df[~df.is_structure]
    assert objs.category.nunique() >= 40
    assert {"wall", "floor", "ceiling"} <= set(df[df.is_structure].category)
    assert set(objs.place) >= {"floor", "surface", "wall"}
    # several instances of some categories that differ in look
    multi = objs.groupby("category").filter(lambda g: len(g) >= 2)
    assert multi.category.nunique() >= 8
    for _, g in multi.groupby("category"):
        assert g.attributes.nunique() >= min(len(g), 2)
    assert set(objs.split) == {"seen", "synonym", "unseen"}
    assert df.instance_id.tolist() == list(range(len(df)))
    rtypes = {r.type for r in h.rooms}
    assert {"living room", "kitchen", "bedroom", "bathroom"} <= rtypes


def test_walls_are_26m_with_doors_and_house_is_connected(demo_house):
    h = demo_house
    walls = [i for i in h.instances if i.category == "wall"]
    assert all(abs(w.box_max[1] - 2.6) < 1e-9 for w in walls)
    assert len(h.doors) >= len(h.rooms) - 1
    nav = h.navigable(0.17)
    lab, n = ndimage.label(nav)
    sizes = np.bincount(lab.ravel())[1:]
    assert sizes.max() >= 0.95 * nav.sum()
    main = np.argmax(sizes) + 1
    for r in h.rooms:                        # every room is reachable
        assert ((lab == main) & (h.room_map == r.index)).any()


def test_small_objects_rest_on_their_support(demo_house):
    df = demo_house.instances_table().set_index("instance_id")
    small = df[df.place == "surface"]
    assert len(small) >= 10
    for iid, row in small.iterrows():
        sup = df.loc[row.support_id]
        assert row.box_min[0] >= sup.box_min[0] - 1e-6 and row.box_max[0] <= sup.box_max[0] + 1e-6
        assert row.box_min[2] >= sup.box_min[2] - 1e-6 and row.box_max[2] <= sup.box_max[2] + 1e-6
        assert row.box_min[1] <= sup.box_max[1] + 1e-6


def test_same_seed_same_house_other_seed_other_house():
    a, b, c = generate_house(tiny_scene(0)), generate_house(tiny_scene(0)), generate_house(tiny_scene(1))
    pd.testing.assert_frame_equal(a.instances_table(), b.instances_table())
    for x, y in zip(a.mesh(), b.mesh()):
        np.testing.assert_array_equal(x, y)
    assert not a.instances_table()[["category", "room"]].equals(c.instances_table()[["category", "room"]]) or \
        not np.array_equal(a.mesh()[0], c.mesh()[0])


def test_bad_house_config_is_a_user_error():
    with pytest.raises(UserError, match="n_rooms"):
        generate_house(SceneConfig(n_rooms=0))
    with pytest.raises(UserError, match="area_m2"):
        generate_house(SceneConfig(n_rooms=9, area_m2=20.0))


def test_catalogue_splits_and_synonyms():
    assert len([c for c in cat.CATEGORIES.values()]) >= 40
    assert cat.query_name("couch") == "sofa" and cat.split_of("couch") == "synonym"
    assert cat.split_of("teddy bear") == "unseen" and cat.query_name("teddy bear") == "teddy bear"
    assert cat.query_name("bed") == "bed"
