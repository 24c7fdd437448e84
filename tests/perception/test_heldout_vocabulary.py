"""Held-out vocabulary: the sensor's training captions never name an unseen category, and the dev/test
text goals share no template, attribute word or relation phrasing with them."""

import re

import numpy as np

from pipeline.perception.config import TinyVLMTrainConfig
from pipeline.perception.train_tinyvlm import caption_fields, caption_strings
from pipeline.world import catalogue as cat
from pipeline.world import goals as G


class HashText:
    """A deterministic stand-in for the text tower (the bank's hard negatives only need similarities)."""

    def encode_text(self, texts):
        v = np.stack([np.random.default_rng(list(t.encode()) or [0]).normal(size=16) for t in texts])
        return (v / np.linalg.norm(v, axis=1, keepdims=True)).astype(np.float32)


def _all_fields():
    out = []
    for name, c in cat.CATEGORIES.items():
        for m in c.materials:
            for col in cat.MATERIALS[m][1]:
                out.append((name, col, m, "living room"))
    return out


UNSEEN = [n for n, c in cat.CATEGORIES.items() if c.split == "unseen"]


def _names(text: str, word: str) -> bool:
    return re.search(rf"\b{re.escape(word)}\b", text) is not None


def test_unseen_categories_exist_and_are_in_the_data():
    assert len(UNSEEN) == 6
    f = _all_fields()
    assert {x[0] for x in f} >= set(UNSEEN)          # the objects are in the training fields ...
    assert caption_fields(("guitar", "brown", "wooden", "bedroom"), "object") == ("object", "brown", "wooden", "bedroom")
    assert caption_fields(("chair", "red", "metal", "bedroom"), "object") == ("chair", "red", "metal", "bedroom")


def test_training_captions_name_no_unseen_category():
    tc = TinyVLMTrainConfig()
    banks = caption_strings(_all_fields(), tc, HashText())
    strings = [s for b in banks for s in b]
    assert len(banks) == len(tc.templates) and len(strings) > 1000
    assert any(_names(s, tc.unseen_word) for s in strings)     # ... but captioned by the generic word
    for u in UNSEEN:
        assert not any(_names(s, u) for s in strings), u
    # the control: without the renaming the same bank would name them
    raw = caption_strings(_all_fields(), TinyVLMTrainConfig(unseen_word="guitar"), HashText())
    assert any(_names(s, "guitar") for b in raw for s in b)


def _skeleton(tpl: str) -> str:
    return " ".join(re.sub(r"\{[a-z]+\}", "X", tpl).replace(",", " ").split())


def test_goal_family_shares_no_template_attribute_or_relation_with_training():
    tc = TinyVLMTrainConfig()
    train = {_skeleton(t) for t in tc.templates}
    goal = {_skeleton(t) for t in G.TEXT_TEMPLATES}
    assert not train & goal
    # no training template's fixed words appear in order inside a goal template
    for t in tc.templates:
        fixed = " ".join(w for w in _skeleton(t).split() if w != "X")
        if len(fixed.split()) >= 2:
            assert not any(fixed in _skeleton(g) for g in G.TEXT_TEMPLATES), t
    # attribute synonyms: every catalogue colour / material / size has one, never a training word
    train_words = {w for k in list(cat.COLOURS) + list(cat.MATERIALS) for w in k.split()}
    assert set(G.COLOUR_WORDS) == set(cat.COLOURS) and set(G.MATERIAL_WORDS) == set(cat.MATERIALS)
    for syn in list(G.COLOUR_WORDS.values()) + list(G.MATERIAL_WORDS.values()) + list(G.SIZE_WORDS.values()):
        assert not set(syn.split()) & train_words, syn
    # relations and size words: no training template has one (the goal family names them in most goals)
    from pipeline.world.text_stats import mentions

    for t in tc.templates:
        m = mentions(t.format(category="chair", colour="red", material="wooden", room="kitchen"))
        assert not m["relation"] and not m["size"], t
    for phrases in G.RELATION_PHRASES.values():
        for p in phrases:
            assert mentions(p.format(other="table"))["relation"], p


def test_no_text_goal_equals_a_training_caption_and_paraphrases_use_only_synonyms():
    """Every description of every target of two houses (the goal generator's text) against every caption the
    sensor's training could show for those instances (all templates, with and without hard negatives)."""
    from pipeline.world.house import generate_house
    from pipeline.perception.train_tinyvlm import room_type
    from tests.world.conftest import tiny_scene

    tc = TinyVLMTrainConfig()
    colour_words = {w for k in cat.COLOURS for w in [k]}
    material_words = set(cat.MATERIALS)
    n_para = n = 0
    for seed in (0, 3):
        sc = tiny_scene(seed)
        house = generate_house(sc)
        insts = [i for i in house.instances if not i.is_structure and i.category not in G.NOT_TARGETS]
        fields = [(i.category, i.colour, i.material, room_type(i.room)) for i in insts]
        captions = {s for b in caption_strings(fields, tc, HashText()) for s in b}
        for i in insts:
            tg = G.describe(i, house, sc.goals.near_m, sc.seed + sc.goals.seed_offset, sc.goals.text)
            low = " ".join(tg.text.lower().replace(".", " ").replace(",", " ").split())
            assert tg.text not in captions and low not in {c.lower() for c in captions}, tg.text
            assert _names(tg.text.lower(), cat.query_name(i.category)), tg.text      # the object word, always
            if tg.paraphrase:
                n_para += 1
                assert tg.colour or tg.material or tg.size                          # names an attribute ...
                for w in colour_words | material_words | {"small", "large"}:
                    assert not _names(low, w), (w, tg.text)                          # ... by its synonym only
                for attr, table in ((tg.colour, G.COLOUR_WORDS), (tg.material, G.MATERIAL_WORDS),
                                    (tg.size, G.SIZE_WORDS)):
                    assert not attr or _names(low, table[attr]), tg.text
            n += 1
    assert n > 40 and 0 < n_para < n
