"""House seed splits: the one table that says which procedural houses serve which purpose.

| split | seeds            | used for                                                          |
|-------|------------------|-------------------------------------------------------------------|
| train | 100000 - 199999  | training learned components (the offline image tower)             |
| dev   | 0 - 999          | every design and hyper-parameter choice, for every method alike;  |
|       |                  | the demo house (seed 0) and ``scene.seed=1`` are dev houses       |
| test  | 1000 - 1999      | reporting only; never looked at while choosing anything           |

Ranges are half-open ``[start, stop)``. docs/evaluation.md repeats this table; a test checks both
agree and that no default config or tuning study uses a test seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Iterable, List


@dataclass(frozen=True)
class SeedRange:
    """Half-open range of house seeds ``[start, stop)``."""

    start: int
    stop: int

    def __contains__(self, seed: int) -> bool:
        return self.start <= int(seed) < self.stop

    def take(self, n: int, offset: int = 0) -> List[int]:
        """The first ``n`` seeds of the range after ``offset`` (fails if the range is too short)."""
        if n < 0 or offset < 0 or self.start + offset + n > self.stop:
            raise ValueError(f"cannot take {n} seeds at offset {offset} from [{self.start}, {self.stop})")
        return list(range(self.start + offset, self.start + offset + n))


SPLITS: Dict[str, SeedRange] = {
    "train": SeedRange(100_000, 200_000),
    "dev": SeedRange(0, 1_000),
    "test": SeedRange(1_000, 2_000),
}


def split_of(seed: int) -> str:
    """Name of the split that holds house ``seed``; ValueError for a seed outside every split."""
    for name, rng in SPLITS.items():
        if seed in rng:
            return name
    raise ValueError(f"house seed {seed} is in no split (train/dev/test: {describe()})")


def check_split(seeds: Iterable[int], split: str) -> None:
    """Raise ValueError naming the first seed of ``seeds`` that is not in ``split``."""
    rng = SPLITS[split]
    for s in seeds:
        if s not in rng:
            raise ValueError(f"house seed {s} is not a {split} seed ([{rng.start}, {rng.stop}))")


def describe() -> str:
    return ", ".join(f"{k} {v.start}-{v.stop - 1}" for k, v in SPLITS.items())


def default_seeds(split: str, n: int) -> List[int]:
    """The first ``n`` seeds of ``split``: the houses `make evaluate` (test) or a tuning study (dev) uses."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; choose from {', '.join(SPLITS)}")
    return SPLITS[split].take(n)


if __name__ == "__main__":  # `python -m pipeline.world.splits test 13` -> "1000,1001,...,1012" (Makefile)
    import sys

    if len(sys.argv) != 3:
        sys.exit("usage: python -m pipeline.world.splits SPLIT N")
    print(",".join(str(s) for s in default_seeds(sys.argv[1], int(sys.argv[2]))))
