"""Text goals written like GOAT-Core's: the counting rule by hand, the real figures recounted from the
shared query folder, and the generator's shares on dev houses within 5 points of the real ones."""

from pathlib import Path

import pytest
from omegaconf import OmegaConf

from pipeline.world import goals as G
from pipeline.world.text_stats import KINDS, description_stats, mentions, real_descriptions

from .test_goat_core import real_queries_dir

TOLERANCE = 0.05          # share points
DEV_HOUSES = (2, 3, 4)    # the tuning studies' dev houses (conf/tune/*.yaml)


def test_mentions_by_hand():
    m = mentions("A dark wood, three-drawer nightstand with a lit lamp, positioned to the left of the bed.")
    assert m == {"room": False, "relation": True, "colour": True, "material": True, "size": False}
    # a room word that starts an object name is not a room; "in the kitchen" is
    assert not mentions("a brown bathroom cabinet near a toilet")["room"]
    assert mentions("refrigerator in the kitchen. it is next to the cabinet")["room"]
    assert mentions("overlooking a living room with a large sofa")["room"]
    assert mentions("king size bed")["size"] and not mentions("king size bed")["relation"]
    assert mentions("a timber crimson chair")["colour"] and mentions("a timber crimson chair")["material"]


def test_real_descriptions_recounted():
    texts = real_descriptions(real_queries_dir())
    assert len(texts) == 68                                    # distinct language.txt of more than 3 words
    s = description_stats(texts)
    assert s["median_words"] == 18 and (s["q25_words"], s["q75_words"]) == (15, 20.25)
    got = {k: round(100 * s[k]) for k in KINDS}
    assert got == {"room": 6, "relation": 96, "colour": 44, "material": 40, "size": 10}, got


@pytest.fixture(scope="module")
def generated():
    from pipeline.runner import compose
    from pipeline.world.house import generate_house

    cfg = compose(["scene=eval_house"])
    out = []
    for seed in DEV_HOUSES:
        sc = OmegaConf.to_object(cfg.scene)
        sc.seed = seed
        house = generate_house(sc)
        for i in house.instances:
            if not i.is_structure and i.category not in G.NOT_TARGETS:
                out.append(G.describe(i, house, sc.goals.near_m, seed + sc.goals.seed_offset, sc.goals.text))
    return out


def test_generated_shares_match_the_real_ones(generated):
    real = description_stats(real_descriptions(real_queries_dir()))
    gen = description_stats([g.text for g in generated])
    assert gen["n"] > 200
    for k in KINDS:
        assert abs(gen[k] - real[k]) <= TOLERANCE, (k, gen[k], real[k])
    assert abs(gen["median_words"] - real["median_words"]) <= 2
    assert abs(gen["q25_words"] - real["q25_words"]) <= 3 and abs(gen["q75_words"] - real["q75_words"]) <= 3


def test_named_facts_are_what_the_counter_sees(generated):
    """The counter's verdict agrees with what each description was built to name (colour, material, size,
    room; a relation whenever the house held one), so the shares measure the generator, not the lexicon."""
    for g in generated:
        m = mentions(g.text)
        assert m["colour"] == bool(g.colour) and m["material"] == bool(g.material), g.text
        assert m["size"] == bool(g.size) and m["room"] == bool(g.room_type), g.text
        assert m["relation"] == bool(g.relations), g.text
    share = sum(g.paraphrase for g in generated) / len(generated)
    assert 0.15 < share < 0.35                                 # the marked paraphrase split (config: 0.25)


def test_cli_prints_the_real_table(capsys):
    from pipeline.world.text_stats import main

    assert main([str(real_queries_dir())]) == 0
    out = capsys.readouterr().out
    assert "| GOAT-Core (real) | 68 | 6 % | 96 % | 44 % | 40 % | 10 % | 18 [15, 20] |" in out
    assert main([str(Path("/nonexistent-queries"))]) == 2
