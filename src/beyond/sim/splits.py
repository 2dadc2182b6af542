"""Disjoint scene-seed ranges defining the train, val and test splits."""

from __future__ import annotations

SPLITS: dict[str, range] = {
    "train": range(0, 1_000_000),
    "val": range(1_000_000, 1_100_000),
    "test": range(2_000_000, 2_100_000),
}


def split_seeds(split: str, num_scenes: int, first: int = 0) -> list[int]:
    """The seeds of ``num_scenes`` scenes of ``split``, starting at its ``first``-th scene."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    seeds = SPLITS[split]
    if num_scenes < 1 or first < 0 or first + num_scenes > len(seeds):
        raise ValueError(f"split {split!r} has {len(seeds)} scenes; cannot take {num_scenes} from index {first}")
    return list(seeds[first:first + num_scenes])


def split_of_seed(seed: int) -> str | None:
    """The split a scene seed belongs to, or None if it is outside every split's range."""
    for name, r in SPLITS.items():
        if seed in r:
            return name
    return None


def parse_seed_range(text: str) -> list[int]:
    """'100:110' -> [100, ..., 109]; '7' -> [7]; '1,5,9' -> [1, 5, 9]."""
    try:
        if ":" in text:
            a, b = text.split(":", 1)
            out = list(range(int(a), int(b)))
        else:
            out = [int(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"invalid seed range {text!r}; use 'A:B', 'N' or 'A,B,C'") from None
    if not out or min(out) < 0:
        raise ValueError(f"seed range {text!r} is empty or negative")
    return out
