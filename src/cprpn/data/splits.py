"""Dataset splits as disjoint ranges of environment seeds (DESIGN §3).

An environment seed fixes everything about one environment: the forest map
(``cprpn.maps.forest.random_forest(seed, density)``) and its start/goal pairs, whose generator is
seeded from ``(env_seed, PAIR_SALT)``. Environment ``k`` of a build with seed offset ``S`` has seed
``S + k``, so any subset of a build can be recomputed alone, in any order, on any machine.

| split        | seeds                  | density |
|--------------|------------------------|---------|
| train        | [0, 100_000)           | dense   |
| val          | [100_000, 110_000)     | dense   |
| test-dense   | [200_000, 210_000)     | dense   |
| test-sparse  | [300_000, 310_000)     | sparse  |

The ranges never overlap, so no test environment can appear in training.
"""
from __future__ import annotations

from dataclasses import dataclass

from cprpn.errors import ConfigError

# Mixed into the start/goal generator's seed so pair sampling never shares a stream with the map
# generator, whatever that uses internally.
PAIR_SALT = 0x0C0_22D0


@dataclass(frozen=True)
class Split:
    """A named, half-open range ``[start, stop)`` of environment seeds and its map density."""

    name: str
    start: int
    stop: int
    density: str

    @property
    def size(self) -> int:
        return self.stop - self.start


SPLITS: dict[str, Split] = {
    s.name: s
    for s in (
        Split("train", 0, 100_000, "dense"),
        Split("val", 100_000, 110_000, "dense"),
        Split("test-dense", 200_000, 210_000, "dense"),
        Split("test-sparse", 300_000, 310_000, "sparse"),
    )
}


def get_split(name: str) -> Split:
    """The split called ``name`` ("train", "val", "test-dense", "test-sparse"; "_" also accepted)."""
    key = str(name).strip().lower().replace("_", "-")
    if key not in SPLITS:
        raise ConfigError(f"unknown split {name!r}; choose one of {', '.join(SPLITS)}")
    return SPLITS[key]


def split_seed_offset(name: str) -> int:
    """First environment seed of split ``name``."""
    return get_split(name).start


def check_split_capacity(name: str, n_envs: int) -> None:
    """Raise ConfigError when ``n_envs`` environments would run past the end of split ``name``."""
    split = get_split(name)
    if n_envs > split.size:
        raise ConfigError(f"split {split.name!r} holds {split.size} environments, {n_envs} requested")


def split_of_seed(seed: int) -> str | None:
    """Name of the split an environment seed belongs to, or None if it lies in no split."""
    for s in SPLITS.values():
        if s.start <= seed < s.stop:
            return s.name
    return None
