"""Box sequences for evaluation and training, deterministic by seed.

Every dataset yields `Episode`s: a container type, how many containers may be used, the boxes in
arrival order, and the optimum number of containers where it is known.

- `cut`: the seed's set. N containers (default 10 of 80 x 45 x 45) are cut into boxes by random
  guillotine cuts: a piece whose longest side exceeds `max_side` (25) is cut across one of its
  sides longer than `max_side` (chosen with probability proportional to length), at a uniform
  integer position that leaves both parts at least `min_side` (5) long. So every side lies in
  [min_side, max_side] (except a container side that is already shorter), the boxes fill the N
  containers exactly, and the optimum is N containers. Boxes arrive shuffled; all three
  dimensions may point up. max_containers defaults to 16 (the seed's line of containers).
- `rs`: random sizes, each side uniform in 1..5, one 10 x 10 x 10 bin (the PCT paper's setting);
  the episode ends at the first box that fits nowhere (`stop_at_first_unplaced`).
- `thpack`: OR-Library files thpack1..9 (Bischoff & Ratcliff BR1-7, Loh & Nee, Ivancic). Each
  box type line is `i l fl w fw h fh q`: the flag after a dimension says whether it may stand
  vertical. Boxes arrive in a seeded random order. thpack1-8 are single-container problems (the
  run continues past a box that fits nowhere); thpack9 is multi-container (fewest containers).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from service.engine import DIMENSIONS, Box, ContainerSpec

DATA_DIR = Path(
    os.environ.get("PACKING_THPACK_DIR", Path(__file__).resolve().parents[1].parent / "shared/data/orlib-thpack")
)
"""Where the OR-Library files live (../shared/data/orlib-thpack next to the checkout by default)."""


@dataclass(frozen=True)
class Episode:
    name: str
    container: ContainerSpec
    max_containers: int
    boxes: tuple[Box, ...]
    optimum: int | None = None
    """Known optimal number of containers (cut: N), else None."""
    stop_at_first_unplaced: bool = False
    """End the episode at the first box that fits nowhere (the PCT protocol) instead of skipping it."""
    types: tuple[ContainerSpec, ...] = ()
    """Several container types to choose among (ShipmentState's types); `container` is then their frame."""

    @property
    def box_volume(self) -> int:
        return sum(b.volume for b in self.boxes)


@dataclass(frozen=True)
class CutPiece:
    """A piece of the guillotine cut where it lies in the perfect packing: container c, minimum corner
    (x, y, z), extent (dx, dy, dz) along x, y, z."""

    c: int
    x: int
    y: int
    z: int
    dx: int
    dy: int
    dz: int


def cut_pieces(
    rng: np.random.Generator, container: ContainerSpec, n_containers: int, min_side: int = 5, max_side: int = 25
) -> list[CutPiece]:
    """The guillotine cut of `n_containers` containers (see the module docstring), each final piece
    where it lies, in generation order (the cut's depth-first order: the piece list as produced)."""
    if min_side < 1 or max_side < 2 * min_side - 1:
        raise ValueError("need 1 <= min_side and max_side >= 2 * min_side - 1 so that every long piece can be cut")
    pieces: list[CutPiece] = []
    for c in range(n_containers):
        # (origin x, y, z, sides along x, y, z)
        stack = [(0, 0, 0, container.length, container.width, container.height)]
        while stack:
            *origin, sx, sy, sz = stack.pop()
            piece = (sx, sy, sz)
            long_axes = [a for a in range(3) if piece[a] > max_side]
            if not long_axes:
                pieces.append(CutPiece(c, origin[0], origin[1], origin[2], sx, sy, sz))
                continue
            weights = np.array([piece[a] for a in long_axes], dtype=np.float64)
            axis = long_axes[int(rng.choice(len(long_axes), p=weights / weights.sum()))]
            cut = int(rng.integers(min_side, piece[axis] - min_side + 1))
            a, b = list(piece), list(piece)
            a[axis], b[axis] = cut, piece[axis] - cut
            far = list(origin)
            far[axis] += cut
            stack.extend([(origin[0], origin[1], origin[2], a[0], a[1], a[2]),
                          (far[0], far[1], far[2], b[0], b[1], b[2])])
    return pieces


def cut_boxes(
    rng: np.random.Generator, container: ContainerSpec, n_containers: int, min_side: int = 5, max_side: int = 25
) -> list[Box]:
    """Guillotine-cut `n_containers` containers into boxes (see the module docstring), shuffled."""
    boxes = [Box(p.dx, p.dy, p.dz) for p in cut_pieces(rng, container, n_containers, min_side, max_side)]
    order = rng.permutation(len(boxes))
    return [boxes[i] for i in order]


def cut_packing(
    seed: int, n_containers: int = 10, container: ContainerSpec | None = None, min_side: int = 5, max_side: int = 25
) -> list[CutPiece]:
    """The perfect packing behind cut episode 0 of dataset seed `seed` (the same RNG stream as
    cut_episodes: the episode's boxes are these pieces, shuffled), placed bottom-up: by container,
    then resting level z, then generation order. In that order every piece rests on the pieces before
    it with its whole footprint at level z (the cut fills each container exactly), so each is feasible
    under every support rule."""
    rng = np.random.default_rng([seed, 0])
    pieces = cut_pieces(rng, container or ContainerSpec(80, 45, 45), n_containers, min_side, max_side)
    order = sorted(range(len(pieces)), key=lambda i: (pieces[i].c, pieces[i].z, i))
    return [pieces[i] for i in order]


def cut_episodes(
    episodes: int,
    seed: int = 0,
    n_containers: int = 10,
    container: ContainerSpec | None = None,
    max_containers: int = 16,
    min_side: int = 5,
    max_side: int = 25,
) -> Iterator[Episode]:
    container = container or ContainerSpec(80, 45, 45)
    for e in range(episodes):
        rng = np.random.default_rng([seed, e])
        boxes = cut_boxes(rng, container, n_containers, min_side, max_side)
        yield Episode(f"cut-{seed}-{e}", container, max_containers, tuple(boxes), optimum=n_containers)


def rs_episodes(
    episodes: int,
    seed: int = 0,
    n_boxes: int = 200,
    side: int = 10,
    max_item: int = 5,
    vertical: frozenset[str] = frozenset(DIMENSIONS),
) -> Iterator[Episode]:
    """PCT's random-size setting. 200 boxes always outnumber what a 10^3 bin can take.

    vertical: the dimensions every box may stand on (all three: 6 rotations; {"height"}: kept upright).
    """
    container = ContainerSpec(side, side, side)
    for e in range(episodes):
        rng = np.random.default_rng([seed, e, 1])
        sizes = rng.integers(1, max_item + 1, size=(n_boxes, 3))
        boxes = tuple(Box(int(a), int(b), int(c), vertical) for a, b, c in sizes)
        yield Episode(f"rs-{seed}-{e}", container, 1, boxes, stop_at_first_unplaced=True)


PALLET = ContainerSpec(120, 80, 150)
"""A Euro pallet's footprint, 120 x 80 cm, loaded up to 150 cm."""


def parcel_episodes(
    episodes: int,
    seed: int = 0,
    n_boxes: int = 250,
    upright_share: float = 0.3,
    container: ContainerSpec = PALLET,
    max_containers: int = 16,
) -> Iterator[Episode]:
    """Mixed parcels on pallets: sides length 15..60, width 10..45, height 5..40 cm, independent and
    uniform; a share `upright_share` of them is "this side up" (vertical = height only). 250 parcels
    are about four to five pallets' worth."""
    for e in range(episodes):
        rng = np.random.default_rng([seed, e, 2])
        boxes = []
        for _ in range(n_boxes):
            upright = rng.random() < upright_share
            vertical = frozenset({"height"}) if upright else frozenset(DIMENSIONS)
            boxes.append(
                Box(int(rng.integers(15, 61)), int(rng.integers(10, 46)), int(rng.integers(5, 41)), vertical)
            )
        yield Episode(f"parcels-{seed}-{e}", container, max_containers, tuple(boxes))


PALLET_PAYLOAD = 150.0
"""kg a weighted parcel pallet may hold: chosen to bind (the parcels, packed without weights, put about 150 kg on
each of their pallets)."""
WEIGHTED_PARCELS = {
    "parcels-weighted": (True, True, 0.15),
    "parcels-payload": (True, False, 0.0),
    "parcels-bearing": (False, True, 0.0),
    "parcels-fragile": (False, True, 0.15),
}
"""Dataset name -> (payload, max_loads, fragile share) of weighted_parcel_episodes."""


def weighted_parcel_episodes(
    episodes: int,
    seed: int = 0,
    payload: bool = True,
    max_loads: bool = True,
    fragile_share: float = 0.15,
    label: str = "parcels-weighted",
) -> Iterator[Episode]:
    """The parcels episodes (the same sizes, in the same order) with weights, and optionally a pallet
    payload of PALLET_PAYLOAD kg, max_loads and a share of fragile boxes, all drawn from a stream of
    their own: weight = volume x a density uniform in 50..400 kg/m^3 (a 30 x 25 x 20 cm parcel: 0.75
    to 6 kg); max_load = footprint (length x width, cm^2) x a strength uniform in 0.01..0.05 kg/cm^2
    (that parcel carries 7.5 to 37.5 kg); a share `fragile_share` of the parcels is fragile (max_load 0)."""
    for parcels in parcel_episodes(episodes, seed):
        e = int(parcels.name.rsplit("-", 1)[1])
        rng = np.random.default_rng([seed, e, 3])
        boxes = []
        for b in parcels.boxes:
            weight = round(b.volume * float(rng.uniform(50, 400)) / 1e6, 3)
            strength = float(rng.uniform(0.01, 0.05))
            fragile = rng.random() < fragile_share
            max_load = (0.0 if fragile else round(b.length * b.width * strength, 3)) if max_loads else None
            boxes.append(Box(b.length, b.width, b.height, b.vertical, weight=weight, max_load=max_load))
        container = (
            ContainerSpec(PALLET.length, PALLET.width, PALLET.height, PALLET_PAYLOAD) if payload else parcels.container
        )
        name = parcels.name.replace("parcels", label, 1)
        yield Episode(name, container, parcels.max_containers, tuple(boxes))


PALLET_TYPES = (
    ContainerSpec(120, 80, 150, name="euro", cost=1.0),
    ContainerSpec(80, 60, 150, name="half", cost=0.6),
)
"""The parcels-types dataset's pallets: a Euro pallet and a half pallet at 60 % of its price (half its area)."""


def typed_parcel_episodes(episodes: int, seed: int = 0) -> Iterator[Episode]:
    """The parcels episodes (same sizes and order, no weights) with two pallet types, PALLET_TYPES."""
    for parcels in parcel_episodes(episodes, seed):
        name = parcels.name.replace("parcels", "parcels-types", 1)
        yield Episode(name, PALLET, parcels.max_containers, parcels.boxes, types=PALLET_TYPES)


BR_CONTAINER = ContainerSpec(587, 233, 220)
"""Bischoff & Ratcliff's container, cm."""


def br_like_episodes(episodes: int, seed: int = 0, n_types: int | None = None) -> Iterator[Episode]:
    """Generated instances in the style of BR1-7 (for tuning, never the reported files): one
    587 x 233 x 220 container; 3, 5, 8, 10, 12, 15 or 20 box types, each of length 30..120, width
    25..100 and height 20..80 cm, then sorted so that length >= width >= height (as Bischoff &
    Ratcliff's generator draws them); a sixth of the types may stand only on their largest face ("this
    side up"), a third also on their side (width vertical), the rest any way up; about as many boxes of
    each type, together one container's volume (as in BR's files, whose counts vary little within a
    problem). Boxes arrive in random order; a box that fits nowhere is skipped."""
    container = BR_CONTAINER
    for e in range(episodes):
        rng = np.random.default_rng([seed, e, 3])
        types = n_types or int(rng.choice([3, 5, 8, 10, 12, 15, 20]))
        kinds = []
        for _ in range(types):
            # Drawn from the three ranges, then sorted: length >= width >= height, as in BR's files.
            sides = sorted((int(rng.integers(lo, hi + 1)) for lo, hi in ((30, 120), (25, 100), (20, 80))), reverse=True)
            length, width, height = sides
            u = rng.random()
            if u < 1 / 6:
                vertical = frozenset({"height"})
            elif u < 1 / 2:
                vertical = frozenset({"height", "width"})
            else:
                vertical = frozenset(DIMENSIONS)
            kinds.append(Box(length, width, height, vertical))
        # About as many boxes of each type (BR's counts vary little within a problem), scaled so
        # that together they hold one container's volume.
        weight = rng.uniform(0.7, 1.3, types)
        scale = container.volume / sum(w * kind.volume for w, kind in zip(weight, kinds, strict=True))
        boxes: list[Box] = []
        for kind, w in zip(kinds, weight, strict=True):
            boxes.extend([kind] * max(1, round(w * scale)))
        order = rng.permutation(len(boxes))
        yield Episode(f"brlike-{seed}-{e}", container, 1, tuple(boxes[i] for i in order))


def imm_like_episodes(episodes: int, seed: int = 0) -> Iterator[Episode]:
    """Generated instances in the style of thpack9 (Ivancic et al.; for tuning, never the reported file):
    one container type with sides of 10..70 cells, 2 to 5 box kinds, each side a fifth to seven tenths
    of a container side (a kind may turn any way up), 20 to 60 copies of each; up to 64 containers, the
    figure is how many are used. Boxes arrive in random order."""
    for e in range(episodes):
        rng = np.random.default_rng([seed, e, 9])
        length, width, height = (int(v) for v in rng.integers(10, 71, 3))
        container = ContainerSpec(length, width, height)
        boxes: list[Box] = []
        for _ in range(int(rng.integers(2, 6))):
            turned = rng.permutation((length, width, height))
            a, b, c = (max(1, round(float(side) * rng.uniform(0.2, 0.7))) for side in turned)
            boxes.extend([Box(a, b, c)] * int(rng.integers(20, 61)))
        order = rng.permutation(len(boxes))
        yield Episode(f"immlike-{seed}-{e}", container, 64, tuple(boxes[i] for i in order))


def imm_tiling_episodes(episodes: int, seed: int = 0) -> Iterator[Episode]:
    """imm-like, but with box sides that divide the container's (for tuning, never the reported file): each
    side of a kind is one container side (the sides in a random turn) over 1..5, the first halved while
    the box would be more than half the container; as in thpack9, whole multiples of a box tile the
    container, which random fractions of its sides (imm-like) rarely do."""
    for e in range(episodes):
        rng = np.random.default_rng([seed, e, 19])
        length, width, height = (int(v) for v in rng.integers(10, 71, 3))
        boxes: list[Box] = []
        for _ in range(int(rng.integers(2, 6))):
            turned = rng.permutation((length, width, height))
            a, b, c = (max(1, int(side) // int(rng.integers(1, 6))) for side in turned)
            if 2 * a * b * c > length * width * height:
                a = max(1, a // 2)
            boxes.extend([Box(a, b, c)] * int(rng.integers(20, 61)))
        order = rng.permutation(len(boxes))
        yield Episode(f"immtiling-{seed}-{e}", ContainerSpec(length, width, height), 64, tuple(boxes[i] for i in order))


@dataclass(frozen=True)
class ThpackProblem:
    file: int
    number: int
    container: ContainerSpec
    box_types: tuple[tuple[Box, int], ...]
    """(box, quantity) per box type."""


def parse_thpack(text: str, with_seed: bool) -> list[ThpackProblem]:
    """Parse one OR-Library thpack file. thpack1-7 carry a seed after each problem number."""
    tokens = text.split()
    pos = 0

    def take() -> int:
        nonlocal pos
        value = int(tokens[pos])
        pos += 1
        return value

    problems: list[ThpackProblem] = []
    count = take()
    for _ in range(count):
        number = take()
        if with_seed:
            take()
        container = ContainerSpec(take(), take(), take())
        types = []
        for _ in range(take()):
            take()  # box type index
            dims, flags = [], []
            for _ in range(3):
                dims.append(take())
                flags.append(take())
            quantity = take()
            vertical = frozenset(d for d, f in zip(DIMENSIONS, flags, strict=True) if f == 1)
            types.append((Box(dims[0], dims[1], dims[2], vertical), quantity))
        problems.append(ThpackProblem(0, number, container, tuple(types)))
    return problems


def load_thpack(file: int, data_dir: Path | None = None) -> list[ThpackProblem]:
    path = (data_dir or DATA_DIR) / f"thpack{file}.txt"
    problems = parse_thpack(path.read_text(), with_seed=file <= 7)
    return [ThpackProblem(file, p.number, p.container, p.box_types) for p in problems]


def thpack_episodes(
    file: int,
    problems: int | None = None,
    seed: int = 0,
    data_dir: Path | None = None,
    max_containers: int | None = None,
) -> Iterator[Episode]:
    """Episodes of one thpack file (the first `problems` of it), boxes in a seeded random order."""
    multi = file == 9
    for p in load_thpack(file, data_dir)[:problems]:
        boxes = [box for box, q in p.box_types for _ in range(q)]
        rng = np.random.default_rng([seed, file, p.number])
        order = rng.permutation(len(boxes))
        limit = max_containers or (64 if multi else 1)
        yield Episode(f"thpack{file}-{p.number}", p.container, limit, tuple(boxes[i] for i in order))


DATASETS = (
    "cut", "rs", "rs-upright", "parcels", *WEIGHTED_PARCELS, "parcels-types", "br-like", "imm-like", "imm-tiling",
    "imm", "thpack1..thpack9",
    "br1..br7",
)
"""The dataset names `episodes` takes (imm = thpack9, the Ivancic multi-container problems)."""


def episodes(name: str, count: int, seed: int = 0) -> Iterator[Episode]:
    """Dataset by name (DATASETS): BR N = thpack N for N in 1..7."""
    if name == "cut":
        return cut_episodes(count, seed)
    if name == "rs":
        return rs_episodes(count, seed)
    if name == "rs-upright":
        return rs_episodes(count, seed, vertical=frozenset({"height"}))
    if name == "parcels":
        return parcel_episodes(count, seed)
    if name == "parcels-types":
        return typed_parcel_episodes(count, seed)
    if name in WEIGHTED_PARCELS:
        payload, max_loads, fragile_share = WEIGHTED_PARCELS[name]
        return weighted_parcel_episodes(count, seed, payload, max_loads, fragile_share, name)
    if name == "br-like":
        return br_like_episodes(count, seed)
    if name == "imm-like":
        return imm_like_episodes(count, seed)
    if name == "imm-tiling":
        return imm_tiling_episodes(count, seed)
    if name == "imm":
        return thpack_episodes(9, count, seed)
    for prefix in ("thpack", "br"):
        if name.startswith(prefix) and name[len(prefix) :].isdigit():
            number = int(name[len(prefix) :])
            if prefix == "br" and not 1 <= number <= 7:
                break
            return thpack_episodes(number, count, seed)
    raise ValueError(f"unknown dataset {name!r}: use {', '.join(DATASETS)}")
