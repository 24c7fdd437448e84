"""What text-goal descriptions mention: room, neighbouring object / relation, colour, material, size, length.

One counting rule for the real GOAT-Core descriptions and for the procedural ones
(:mod:`pipeline.world.goals`), so that the two can be compared (docs/evaluation.md, "Text goals",
and ``tests/world/test_text_stats.py``)::

    python -m pipeline.world.text_stats [QUERIES_DIR]      # default ../shared/goat-core/queries

A description is tokenised into lower-case words (letters only; "dark-wood" -> "dark", "wood").
It *mentions*

* a **room** when a room-type word (:data:`ROOM_WORDS`) appears that is not the first half of an
  object name ("kitchen cabinet", "bathroom towel", "dining chair": the next word is in
  :data:`COMPOUND_HEADS`);
* a **relation** (a neighbouring object placed relative to the target) when a spatial word or
  phrase of :data:`RELATION_WORDS` appears;
* a **colour** / **material** / **size** when a word of :data:`COLOUR_WORDS` / :data:`MATERIAL_WORDS`
  / :data:`SIZE_WORDS` appears. The lists hold the words of the real descriptions, the catalogue's
  words and the held-out synonyms of the generator; they are disjoint (a word counts for one kind).

Length: whitespace-separated words. Real text goals are ``language.txt`` files of more than three
words (GOAT-Core's modality rule); identical strings are counted once.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np

ROOM_WORDS = ("living room", "dining room", "laundry room", "bedroom", "bathroom", "kitchen", "office",
              "hallway", "corridor", "lounge", "garage", "nursery")
# a room word followed by one of these is part of an object's name, not a room
COMPOUND_HEADS = frozenset(
    "cabinet cabinets counter countertop island shelf shelves towel towels chair chairs table set sink "
    "basin vanity mat rug door window light lamp mirror stool trash".split())
RELATION_WORDS = ("next to", "close to", "closest to", "in front of", "on top of", "top of", "near", "nearby", "beside",
                  "besides", "above", "below", "under", "underneath", "beneath", "left", "right", "between",
                  "behind", "against", "on", "onto", "over", "at", "by", "proximity", "vicinity", "adjacent",
                  "overlooking", "facing", "stacked", "mounted", "hanging", "resting", "holding", "supporting",
                  "beneath", "alongside", "surrounded", "opposite")
COLOUR_WORDS = frozenset(
    # real descriptions and the catalogue (pipeline/world/catalogue.py COLOURS)
    "white black grey gray brown blue red yellow green teal tan orange pink purple beige cream off silver "
    "gold golden navy dark light brownish yellowish bright pale "
    # held-out synonyms of the generator (pipeline/world/goals.py COLOUR_WORDS)
    "crimson azure emerald mustard snowy ebony slate chestnut sandy tangerine rose violet turquoise indigo "
    "ivory walnut chrome".split())
MATERIAL_WORDS = frozenset(
    "wood wooden leather metal steel stainless glass granite stone marble ceramic porcelain fabric cloth "
    "velvet plastic wicker carpeted tile tiled mosaic iron brass woollen wool cotton "
    # held-out synonyms of the generator
    "timber hide plush acrylic crystal rattan knitted lacquered painted".split())
SIZE_WORDS = frozenset("small large big little tall long short tiny huge wide narrow king queen compact "
                       "oversized giant mini".split())
KINDS = ("room", "relation", "colour", "material", "size")


def words(text: str) -> list[str]:
    """Lower-case letter-only tokens of ``text``."""
    return re.findall(r"[a-z]+", str(text).lower())


def _has_phrase(tokens: list[str], phrase: str) -> list[int]:
    """Start indices where the words of ``phrase`` appear consecutively in ``tokens``."""
    p = phrase.split()
    return [i for i in range(len(tokens) - len(p) + 1) if tokens[i:i + len(p)] == p]


def mentions(text: str) -> dict[str, bool]:
    """{room, relation, colour, material, size: whether ``text`` mentions one} (module rule)."""
    t = words(text)
    room = False
    for r in ROOM_WORDS:
        n = len(r.split())
        for i in _has_phrase(t, r):
            nxt = t[i + n] if i + n < len(t) else ""
            if nxt not in COMPOUND_HEADS:
                room = True
    rel = any(_has_phrase(t, r) for r in RELATION_WORDS)
    s = set(t)
    return {"room": room, "relation": rel, "colour": bool(s & COLOUR_WORDS), "material": bool(s & MATERIAL_WORDS),
            "size": bool(s & SIZE_WORDS)}


def description_stats(texts) -> dict:
    """Shares (0..1) of the descriptions mentioning each of :data:`KINDS`, and their length in words
    (``n``, ``median_words``, ``q25_words``, ``q75_words``, ``mean_words``, ``min_words``, ``max_words``)."""
    texts = [str(t) for t in texts]
    if not texts:
        raise ValueError("description_stats: no descriptions")
    m = [mentions(t) for t in texts]
    n_words = np.array([len(t.split()) for t in texts], float)
    out = {"n": len(texts)}
    out.update({k: float(np.mean([x[k] for x in m])) for k in KINDS})
    out.update(median_words=float(np.median(n_words)), q25_words=float(np.percentile(n_words, 25)),
               q75_words=float(np.percentile(n_words, 75)), mean_words=float(n_words.mean()),
               min_words=int(n_words.min()), max_words=int(n_words.max()))
    return out


def real_descriptions(queries_dir) -> list[str]:
    """The distinct GOAT-Core text-goal descriptions under ``queries_dir`` (``language.txt`` of more than
    three words, stripped, identical strings once), sorted."""
    root = Path(queries_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no GOAT-Core queries folder (expected ../shared/goat-core/queries)")
    out = set()
    for f in root.rglob("language.txt"):
        s = " ".join(f.read_text().split())
        if len(s.split()) > 3:
            out.add(s)
    return sorted(out)


def table(rows: dict[str, dict]) -> str:
    """Markdown table of several :func:`description_stats` results (name -> stats)."""
    lines = ["| Descriptions | n | room | relation | colour | material | size | words: median [q25, q75] |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, s in rows.items():
        lines.append(f"| {name} | {s['n']} | " + " | ".join(f"{100 * s[k]:.0f} %" for k in KINDS)
                     + f" | {s['median_words']:.0f} [{s['q25_words']:.0f}, {s['q75_words']:.0f}] |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    qdir = Path(argv[0]) if argv else Path(__file__).resolve().parents[2] / ".." / "shared" / "goat-core" / "queries"
    try:
        texts = real_descriptions(qdir)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(table({"GOAT-Core (real)": description_stats(texts)}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
