"""service.render: the painter's order against an independent ray-cast oracle, the SVG's structure, the colours."""

from __future__ import annotations

import itertools
import random
import xml.etree.ElementTree as ET
from collections.abc import Sequence

import pytest

from service.engine import Box, ContainerSpec, Placement, ShipmentState
from service.policies import make_policy
from service.render import DrawnBox, Piece, box_colour, painter_order, render_container_svg

SVG = "{http://www.w3.org/2000/svg}"


def packed(container: ContainerSpec, policy: str, seed: int, boxes: int) -> list[DrawnBox]:
    """The boxes of container 0 after loading `boxes` random boxes with `policy` (a real heightmap packing)."""
    rng = random.Random(seed)
    state = ShipmentState(container, 3)
    chooser = make_policy(policy)
    drawn = []
    for seq in range(1, boxes + 1):
        side = max(2, min(container.length, container.width, container.height) // 2)
        box = Box(rng.randint(1, side), rng.randint(1, side), rng.randint(1, side))
        p = chooser.choose(state, box)
        if p is None:
            continue
        state.place(p)
        if p.container == 0:
            drawn.append(DrawnBox(seq, f"B{seq}", p))
    return drawn


def _segment(lo: Sequence[float], hi: Sequence[float], q: Sequence[float]) -> tuple[float, float]:
    """Where the ray q + t·(1, 1, 1) is inside the box [lo, hi): t from enter to leave (empty if enter >= leave)."""
    return max(lo[a] - q[a] for a in range(3)), min(hi[a] - q[a] for a in range(3))


def wrongly_hidden(boxes: Sequence[DrawnBox], order: Sequence[Piece], rays: int, seed: int) -> list[str]:
    """Rays along the view direction (1, 1, 1) through random points: the piece drawn last among those a ray
    meets must belong to the box nearest the viewer, the one whose stretch of the ray lies furthest along it."""
    rng = random.Random(seed)
    top = max(max(b.hi) for b in boxes)
    wrong = []
    for _ in range(rays):
        q = (rng.uniform(0, top), rng.uniform(0, top), rng.uniform(0, top))
        hits = []
        for i, b in enumerate(boxes):
            enter, leave = _segment(b.lo, b.hi, q)
            if enter < leave:
                hits.append((leave, i))
        if len(hits) < 2:
            continue
        nearest = max(hits)[1]
        drawn = [p.index for p in order if (lambda s: s[0] < s[1])(_segment(p.lo, p.hi, q))]
        if drawn[-1] != nearest:
            wrong.append(f"ray through {q}: box #{boxes[nearest].seq} is nearest, #{boxes[drawn[-1]].seq} drawn last")
    return wrong


def whole(boxes: Sequence[DrawnBox], indices: Sequence[int]) -> list[Piece]:
    return [Piece(i, boxes[i].lo, boxes[i].hi, True) for i in indices]


CASES = [
    (ContainerSpec(20, 12, 15), "feature_score", 1, 120),
    (ContainerSpec(20, 12, 15), "first_fit", 2, 120),
    (ContainerSpec(30, 30, 10), "dbl", 3, 150),
    (ContainerSpec(16, 10, 20), "column_building", 4, 120),
    (ContainerSpec(25, 14, 12), "walle", 5, 120),
]


@pytest.mark.parametrize(("container", "policy", "seed", "count"), CASES)
def test_painter_order_hides_only_what_is_behind(container: ContainerSpec, policy: str, seed: int, count: int) -> None:
    boxes = packed(container, policy, seed, count)
    assert len(boxes) >= 15
    order = painter_order(boxes)
    assert {p.index for p in order} == set(range(len(boxes)))
    assert sum(_volume(p) for p in order) == sum(b.at.volume for b in boxes)  # pieces tile their boxes
    assert wrongly_hidden(boxes, order, rays=3000, seed=seed) == []


def _volume(p: Piece) -> int:
    return (p.hi[0] - p.lo[0]) * (p.hi[1] - p.lo[1]) * (p.hi[2] - p.lo[2])


def test_the_oracle_rejects_orders_that_are_wrong() -> None:
    # the check above can fail: the reversed loading order, and the order by lowest corner, hide boxes wrongly
    boxes = packed(ContainerSpec(20, 12, 15), "feature_score", 1, 120)
    assert wrongly_hidden(boxes, whole(boxes, range(len(boxes) - 1, -1, -1)), rays=3000, seed=1)
    by_corner = sorted(range(len(boxes)), key=lambda i: (boxes[i].at.x + boxes[i].at.y, boxes[i].at.z))
    assert wrongly_hidden(boxes, whole(boxes, by_corner), rays=3000, seed=1)


def test_a_packing_with_a_cycle_is_drawn_right_by_splitting() -> None:
    # first fit on this container makes boxes #18, #26, #41 and #35 each partly in front of the next:
    # with whole boxes only (no split allowed) some ray sees the wrong box; with splits none does
    boxes = packed(ContainerSpec(20, 12, 15), "first_fit", 2, 120)
    unsplit = painter_order(boxes, max_splits=0)
    assert all(p.whole for p in unsplit)
    assert wrongly_hidden(boxes, unsplit, rays=3000, seed=2)
    split = painter_order(boxes)
    assert not all(p.whole for p in split)
    assert wrongly_hidden(boxes, split, rays=3000, seed=2) == []


def test_painter_order_of_two_boxes() -> None:
    back = DrawnBox(2, "back", Placement(0, 0, 0, 0, 5, 5, 5))
    front = DrawnBox(1, "front", Placement(0, 5, 0, 0, 5, 5, 5))  # further along x: nearer the viewer, drawn last
    above = DrawnBox(3, "above", Placement(0, 0, 0, 5, 5, 5, 5))
    assert [p.index for p in painter_order([front, back])] == [1, 0]
    assert [p.index for p in painter_order([above, back])] == [1, 0]
    assert painter_order([back, front, above])[0].index == 0
    assert painter_order([]) == []


def test_three_bars_in_a_ring_are_split_until_no_ray_sees_the_wrong_one() -> None:
    # one bar along each axis, each partly in front of the next: no order of the whole bars is right
    bars = [
        DrawnBox(1, "x", Placement(0, 1, 5, 4, 7, 1, 1)),
        DrawnBox(2, "y", Placement(0, 6, 5, 3, 1, 5, 1)),
        DrawnBox(3, "z", Placement(0, 2, 6, 0, 1, 1, 7)),
    ]
    assert wrongly_hidden(bars, painter_order(bars, max_splits=0), rays=5000, seed=3)
    order = painter_order(bars)
    assert sum(_volume(p) for p in order) == 7 + 5 + 7
    assert wrongly_hidden(bars, order, rays=5000, seed=3) == []


def test_svg_has_one_group_per_box_in_painter_order_with_its_seq() -> None:
    container = ContainerSpec(20, 12, 15)
    boxes = packed(container, "feature_score", 1, 120)
    svg = render_container_svg(container, boxes, title="container 0 <test> & co")
    root = ET.fromstring(svg)
    assert root.tag == f"{SVG}svg"
    groups = [g for g in root.iter(f"{SVG}g") if g.get("class") == "box"]
    seqs = [int(g.attrib["data-seq"]) for g in groups]
    assert seqs == sorted(b.seq for b in boxes)  # one group per box, in loading order
    drawing = next(g for g in root.iter(f"{SVG}g") if g.get("class") == "drawing")
    uses = [u.attrib["href"] for u in drawing.iter(f"{SVG}use")]
    assert uses == [f"#box-{boxes[p.index].seq}" for p in painter_order(boxes)]
    assert {"#" + g.attrib["id"] for g in groups} == set(uses)
    for g in groups:
        seq = int(g.attrib["data-seq"])
        assert len(g.findall(f"{SVG}polygon")) == 3
        assert g.find(f"{SVG}text").text == str(seq)  # type: ignore[union-attr]
        assert box_colour(seq) in [p.get("fill") for p in g.findall(f"{SVG}polygon")]
        assert g.attrib["data-box-id"] == f"B{seq}"
    texts = "".join(t.text or "" for t in root.iter(f"{SVG}text"))
    assert "container 0 <test> & co" in texts
    assert "length 20" in texts and "width 12" in texts and "height 15" in texts


def test_an_empty_container_is_its_outline() -> None:
    root = ET.fromstring(render_container_svg(ContainerSpec(587, 233, 220), []))
    assert [g for g in root.iter(f"{SVG}g") if g.get("class") == "box"] == []
    assert len([p for g in root.iter(f"{SVG}g") if g.get("class") == "container" for p in g]) == 3


def test_colours_are_fixed_per_seq_and_differ_between_neighbours() -> None:
    colours = [box_colour(seq) for seq in range(1, 201)]
    assert colours == [box_colour(seq) for seq in range(1, 201)]
    assert all(len(c) == 7 and c.startswith("#") for c in colours)
    assert all(a != b for a, b in itertools.pairwise(colours))
    assert len(set(colours)) > 150


@pytest.mark.parametrize("seed", [7, 8])
def test_packings_with_many_cycles_are_drawn_right(seed: int) -> None:
    # first fit on a deep container: dozens of cycles, so the sort goes on over many split pieces
    boxes = packed(ContainerSpec(40, 24, 30), "first_fit", seed, 400)
    order = painter_order(boxes)
    assert len(order) - len(boxes) >= 20
    assert sum(_volume(p) for p in order) == sum(b.at.volume for b in boxes)
    assert wrongly_hidden(boxes, order, rays=2000, seed=seed) == []
    assert wrongly_hidden(boxes, painter_order(boxes, max_splits=0), rays=2000, seed=seed)
