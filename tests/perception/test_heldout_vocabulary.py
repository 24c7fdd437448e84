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
    # relations: no training template has one, and the goal phrasings are not the plain words
    for phrases in G.RELATION_PHRASES.values():
        for p in phrases:
            assert _skeleton(p.format(other="X")) not in {"on the X", "next to the X"}
