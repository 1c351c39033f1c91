"""The training distribution of a PackMan that serves any container: generated instances of several
container sizes and box distributions, each with its support rule.

    item = training_item(index, base_seed)      # the index-th training episode's kind and dataset seed
    episode, support = mix_episode(item)

Kinds (KINDS, visited in turn: episode i is kind i % len(KINDS)):

- cut at four container sizes (the seed's 80 x 45 x 45 and 60 x 40 x 40, 120 x 80 x 80, 40 x 30 x 30),
  box sides scaled with the container (5..25 at 80 cm), 4 containers cut each (the seed's 10 make a
  ~470-box episode; 4 keep the multi-container decisions at a third of the cost), 8 may open;
- rs (PCT's 10^3 bin, sides 1..5) with support none, corners, and kept upright;
- parcels (mixed parcels on Euro pallets, 30 % this side up);
- br-like (generated Bischoff & Ratcliff-style instances, one 587 x 233 x 220 container).

Seeds: an item's dataset seed is base_seed + index for training, seeds.VAL_SEED + i for validation,
seeds.DEMO_SEED + i for demonstrations; `mix_episode` refuses a seed below seeds.TRAIN_SEED_MIN, so
no item is ever an evaluation episode (those use dataset seed 0 and the OR-Library files), and
`check_training_seeds` keeps the three ranges apart. Every generator seeds its RNG with the dataset
seed and its own stream tag, so the kinds never share an episode either.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from service.engine import ContainerSpec, Support

from .datasets import Episode, br_like_episodes, cut_episodes, parcel_episodes, rs_episodes
from .seeds import DEMO_SEED, TRAIN_SEED_MIN, VAL_SEED, SeedOverlap


def _cut(length: int, width: int, height: int) -> Callable[[int], Episode]:
    scale = length / 80
    low, high = max(2, round(5 * scale)), max(4, round(25 * scale))

    def make(seed: int) -> Episode:
        spec = ContainerSpec(length, width, height)
        ep = next(cut_episodes(1, seed, n_containers=4, container=spec, max_containers=8, min_side=low, max_side=high))
        return Episode(f"cut{length}-{seed}", ep.container, ep.max_containers, ep.boxes, ep.optimum)

    return make


def _rs(upright: bool) -> Callable[[int], Episode]:
    vertical = frozenset({"height"}) if upright else frozenset({"length", "width", "height"})
    return lambda seed: next(rs_episodes(1, seed, vertical=vertical))


KINDS: dict[str, tuple[Callable[[int], Episode], Support]] = {
    "cut80": (_cut(80, 45, 45), Support.CORNERS),
    "rs_none": (_rs(False), Support.NONE),
    "cut60": (_cut(60, 40, 40), Support.CORNERS),
    "rs_corners": (_rs(False), Support.CORNERS),
    "parcels": (lambda seed: next(parcel_episodes(1, seed)), Support.CORNERS),
    "cut120": (_cut(120, 80, 80), Support.CORNERS),
    "rs_upright": (_rs(True), Support.CORNERS),
    "brlike": (lambda seed: next(br_like_episodes(1, seed)), Support.CORNERS),
    "cut40": (_cut(40, 30, 30), Support.CORNERS),
}
"""kind -> (episode of a dataset seed, support rule), in the order training visits them."""
KIND_NAMES = tuple(KINDS)


@dataclass(frozen=True)
class MixItem:
    kind: str
    seed: int


def mix_episode(item: MixItem) -> tuple[Episode, Support]:
    """The item's episode and support; refuses evaluation seeds."""
    if item.seed < TRAIN_SEED_MIN:
        raise SeedOverlap(f"mix seeds must be >= {TRAIN_SEED_MIN} (evaluation uses seed 0); got {item.seed}")
    make, support = KINDS[item.kind]
    return make(item.seed), support


def _items(first_seed: int, count: int, kind: str | None) -> list[MixItem]:
    if kind is not None and kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r}; known: {', '.join(KIND_NAMES)}")
    return [MixItem(kind or KIND_NAMES[i % len(KIND_NAMES)], first_seed + i) for i in range(count)]


def training_item(index: int, base_seed: int = TRAIN_SEED_MIN) -> MixItem:
    if index < 0:
        raise SeedOverlap(f"training index must be >= 0, got {index}")
    return MixItem(KIND_NAMES[index % len(KIND_NAMES)], base_seed + index)


def validation_mix(count: int, kind: str | None = None) -> list[MixItem]:
    """`count` validation items (every kind in turn, or one kind)."""
    return _items(VAL_SEED, count, kind)


def demonstration_mix(count: int, kind: str | None = None) -> list[MixItem]:
    """`count` demonstration items (the expert's episodes)."""
    return _items(DEMO_SEED, count, kind)
