"""The isometric SVG of one container: its back walls, its boxes with their seq numbers, its outline and sides.

The viewer looks down the direction −(1, 1, 1): x (the container's length) runs to the lower left, y (its
width) to the lower right, z up. Each box shows its three faces turned to the viewer (top z = z1, front
x = x1, side y = y1); what is hidden is hidden by drawing order alone (the painter's algorithm).

Painter's order (`painter_order`): box i must be drawn before box j when their screen outlines overlap and i
is behind j. Two boxes that do not intersect are separated on at least one axis; when their outlines
overlap, every separating axis says the same thing (if i ends below j's start on x while j ends below i's
start on y, the two hexagons only touch on screen, on the x − y axis), so "behind" is the low side of a
separating axis. The order is a topological sort of that relation (Kahn's algorithm, ties to the lower
seq, so it stays close to the loading order).

The relation can hold a cycle, and real packings do make them: four boxes of a 20×12×15 container loaded by
first fit, each partly in front of the next around the ring (tests/render). No order of whole boxes is right
then. Such a cycle is broken by splitting its largest box in two across its longest side (a piece hides, and
is hidden, exactly as the box does where it lies), and the sort goes on over the pieces. The SVG
keeps one group per box and draws a split box's pieces as `<use>`s of that group, each clipped to its piece's
outline, so a split shows no seam of its own.

Colours (`box_colour`): the hue steps by the golden angle with each seq, so consecutive boxes, which are
often neighbours, get clearly different hues; the viewer page uses the same colour for each box.
"""

from __future__ import annotations

import colorsys
import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from service.engine import ContainerSpec, Placement

_COS30 = math.cos(math.pi / 6)
_GOLDEN = (math.sqrt(5) - 1) / 2
_BLOCK = 512
"""Rows of the pairwise relation computed at a time: bounds the memory of a container with thousands of boxes."""


@dataclass(frozen=True)
class DrawnBox:
    """One placed box as drawn: its seq in the shipment's log, its box_id, and where it lies in its container."""

    seq: int
    box_id: str
    at: Placement

    @property
    def lo(self) -> tuple[int, int, int]:
        """The corner nearest the container's origin."""
        return self.at.x, self.at.y, self.at.z

    @property
    def hi(self) -> tuple[int, int, int]:
        """The opposite corner, nearest the viewer."""
        p = self.at
        return p.x + p.dx, p.y + p.dy, p.z + p.dz


def box_colour(seq: int) -> str:
    """The box's colour as #rrggbb: hue by the golden angle over seq, fixed saturation and lightness."""
    return _hex(colorsys.hls_to_rgb((seq * _GOLDEN) % 1.0, 0.58, 0.62))


def _hex(rgb: tuple[float, float, float]) -> str:
    return "#" + "".join(f"{round(min(max(v, 0.0), 1.0) * 255):02x}" for v in rgb)


def _shade(colour: str, lightness: float) -> str:
    r, g, b = (int(colour[i:i + 2], 16) / 255 for i in (1, 3, 5))
    h, _, s = colorsys.rgb_to_hls(r, g, b)
    return _hex(colorsys.hls_to_rgb(h, lightness, s))


@dataclass(frozen=True)
class Piece:
    """A part of box `index` to draw: the sub-box [lo, hi) of it (the whole box unless it had to be split)."""

    index: int
    lo: tuple[int, int, int]
    hi: tuple[int, int, int]
    whole: bool


def painter_order(boxes: Sequence[DrawnBox], max_splits: int | None = None) -> list[Piece]:
    """The pieces of `boxes` in a drawing order where nothing is drawn after something it hides (see the module).

    Kahn's algorithm over "i is behind j where their outlines overlap", ties to the lower seq. Stuck on a cycle,
    it halves the cycle's largest piece across its longest side and goes on: the pieces already placed stay
    right (a part of a box is behind whatever the box is behind), only the two halves' relations are new.
    Pieces of one cell form no cycle (x + y + z grows along the relation); past `max_splits` (default 4 per
    box) a cycle is broken by drawing first its piece whose nearest corner lies farthest back.
    """
    pieces = [Piece(i, b.lo, b.hi, True) for i, b in enumerate(boxes)]
    if not pieces:
        return []
    relation = _Relation(pieces)
    seqs = [boxes[p.index].seq for p in pieces]
    placed = [False] * len(pieces)
    waiting = [len(before) for before in relation.predecessors]  # predecessors not yet drawn
    ready = [(seqs[i], i) for i, n in enumerate(waiting) if n == 0]
    heapq.heapify(ready)
    splits_left = 4 * len(boxes) if max_splits is None else max_splits
    order: list[int] = []
    while len(order) < len(pieces):
        if not ready:
            cycle = _cycle(relation.predecessors, placed)
            widest = max(cycle, key=lambda i: (_volume(pieces[i]), -i))
            halves = _halves(pieces[widest]) if splits_left > 0 else None
            if halves is None:
                pick = min(cycle, key=lambda i: (sum(pieces[i].hi), seqs[i]))
                waiting[pick] = 0
                heapq.heappush(ready, (seqs[pick], pick))
                continue
            splits_left -= 1
            for j in relation.successors[widest]:
                waiting[j] -= 1
            pieces[widest] = halves[0]
            pieces.append(halves[1])
            seqs.append(seqs[widest])
            placed.append(False)
            waiting.append(0)
            for k in (widest, len(pieces) - 1):
                relation.reconnect(k, pieces[k])
                waiting[k] = sum(not placed[j] for j in relation.predecessors[k])
                for j in relation.successors[k]:
                    waiting[j] += 1
            for k in (widest, len(pieces) - 1):
                if waiting[k] == 0:
                    heapq.heappush(ready, (seqs[k], k))
            continue
        _, i = heapq.heappop(ready)
        if placed[i]:
            continue
        placed[i] = True
        order.append(i)
        for j in relation.successors[i]:
            waiting[j] -= 1
            if waiting[j] == 0 and not placed[j]:
                heapq.heappush(ready, (seqs[j], j))
    return [pieces[i] for i in order]


def _halves(piece: Piece) -> tuple[Piece, Piece] | None:
    """The piece cut in two across its longest side; None for a single cell."""
    axis = max(range(3), key=lambda a: piece.hi[a] - piece.lo[a])
    if piece.hi[axis] - piece.lo[axis] < 2:
        return None
    cut = (piece.lo[axis] + piece.hi[axis]) // 2
    return (
        Piece(piece.index, piece.lo, _replaced(piece.hi, axis, cut), False),
        Piece(piece.index, _replaced(piece.lo, axis, cut), piece.hi, False),
    )


def _replaced(corner: tuple[int, int, int], axis: int, value: int) -> tuple[int, int, int]:
    x, y, z = (value if a == axis else corner[a] for a in range(3))
    return x, y, z


def _volume(p: Piece) -> int:
    return (p.hi[0] - p.lo[0]) * (p.hi[1] - p.lo[1]) * (p.hi[2] - p.lo[2])


class _Relation:
    """successors[i]: the pieces i is behind where their outlines overlap (drawn after i); predecessors: the
    converse. A piece's outline on screen is the hexagon cut by three slabs: its ranges of x − y, y − z, z − x."""

    def __init__(self, pieces: Sequence[Piece]):
        self.lo = np.array([p.lo for p in pieces], dtype=np.int64)
        self.hi = np.array([p.hi for p in pieces], dtype=np.int64)
        n = len(pieces)
        self.successors: list[list[int]] = [[] for _ in range(n)]
        self.predecessors: list[list[int]] = [[] for _ in range(n)]
        for start in range(0, n, _BLOCK):
            rows = np.arange(start, min(start + _BLOCK, n))
            for i, j in zip(*np.nonzero(self._behind(rows, slice(None))), strict=True):
                self.successors[int(rows[i])].append(int(j))
                self.predecessors[int(j)].append(int(rows[i]))

    def _behind(self, rows: np.ndarray, cols: slice | np.ndarray) -> np.ndarray:
        """[r, c]: piece rows[r] is behind piece cols[c] and their outlines overlap."""
        lo_r, hi_r, lo_c, hi_c = self.lo[rows], self.hi[rows], self.lo[cols], self.hi[cols]
        out = np.ones((len(lo_r), len(lo_c)), dtype=bool)
        for a, b in ((0, 1), (1, 2), (2, 0)):
            out &= (lo_r[:, a, None] - hi_r[:, b, None] < hi_c[None, :, a] - lo_c[None, :, b])
            out &= (lo_c[None, :, a] - hi_c[None, :, b] < hi_r[:, a, None] - lo_r[:, b, None])
        separated = np.zeros_like(out)
        for a in range(3):
            separated |= hi_r[:, a, None] <= lo_c[None, :, a]
        return out & separated

    def reconnect(self, k: int, piece: Piece) -> None:
        """Piece k is now `piece` (a new index k appends it): drop its old relations, compute its new ones."""
        if k == len(self.lo):
            self.lo = np.vstack([self.lo, piece.lo])
            self.hi = np.vstack([self.hi, piece.hi])
            self.successors.append([])
            self.predecessors.append([])
        else:
            for j in self.successors[k]:
                self.predecessors[j].remove(k)
            for j in self.predecessors[k]:
                self.successors[j].remove(k)
            self.lo[k], self.hi[k] = piece.lo, piece.hi
        one = np.array([k])
        everyone = np.arange(len(self.lo))
        after = [int(j) for j in np.nonzero(self._behind(one, everyone)[0])[0] if j != k]
        before = [int(j) for j in np.nonzero(self._behind(everyone, one)[:, 0])[0] if j != k]
        self.successors[k] = after
        self.predecessors[k] = before
        for j in after:
            self.predecessors[j].append(k)
        for j in before:
            self.successors[j].append(k)


def _cycle(predecessors: Sequence[Sequence[int]], placed: Sequence[bool]) -> list[int]:
    """A cycle among the pieces not yet placed, each of which still waits on an unplaced predecessor."""
    node = next(i for i, done in enumerate(placed) if not done)
    seen: dict[int, int] = {}
    path: list[int] = []
    while node not in seen:
        seen[node] = len(path)
        path.append(node)
        node = next(j for j in predecessors[node] if not placed[j])
    return path[seen[node]:]


class _Projection:
    """Isometric model -> pixel coordinates for one container, fitted into `width_px`."""

    def __init__(self, container: ContainerSpec, width_px: int, top_px: float, margin_px: float):
        length, width, height = container.length, container.width, container.height
        corners = [(x, y, z) for x in (0, length) for y in (0, width) for z in (0, height)]
        us = [self._u(*c) for c in corners]
        vs = [self._v(*c) for c in corners]
        self.u0, self.v0 = min(us), min(vs)
        self.scale = (width_px - 2 * margin_px) / (max(us) - self.u0)
        self.margin = margin_px
        self.top = top_px
        self.height_px = top_px + (max(vs) - self.v0) * self.scale + 2 * margin_px

    @staticmethod
    def _u(x: float, y: float, z: float) -> float:
        return (y - x) * _COS30

    @staticmethod
    def _v(x: float, y: float, z: float) -> float:
        return (x + y) * 0.5 - z

    def point(self, x: float, y: float, z: float) -> tuple[float, float]:
        return (
            self.margin + (self._u(x, y, z) - self.u0) * self.scale,
            self.top + self.margin + (self._v(x, y, z) - self.v0) * self.scale,
        )

    def polygon(self, corners: Sequence[tuple[float, float, float]]) -> str:
        return " ".join(f"{px:.1f},{py:.1f}" for px, py in (self.point(*c) for c in corners))


def _faces(b: DrawnBox) -> tuple[list[tuple[int, int, int]], ...]:
    """The three faces a viewer at +x +y +z sees: top, front (x = x1), side (y = y1)."""
    (x0, y0, z0), (x1, y1, z1) = b.lo, b.hi
    top = [(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    front = [(x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)]
    side = [(x0, y1, z0), (x1, y1, z0), (x1, y1, z1), (x0, y1, z1)]
    return top, front, side


def render_container_svg(
    container: ContainerSpec,
    boxes: Sequence[DrawnBox],
    *,
    title: str = "",
    width_px: int = 960,
    side_labels: tuple[str, str, str] | None = None,
) -> str:
    """The SVG document of one container holding `boxes`, with `title` above it.

    side_labels: what is written beside the length, width and height edges (default: their cells,
    "80"); a shipment measured in another unit than 1 cm cells passes its sizes ("1200 mm").

    Each box is one `<g class="box" id="box-SEQ" data-seq=… data-box-id=…>` in `<defs>`, in loading order;
    the drawing is a `<use>` of each piece in painter's order (a split box's pieces clipped to their outlines).
    """
    length, width, height = container.length, container.width, container.height
    proj = _Projection(container, width_px, top_px=28.0 if title else 0.0, margin_px=90.0)
    out: list[str] = [
        f'<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" width="{width_px}" '
        f'height="{proj.height_px:.0f}" viewBox="0 0 {width_px} {proj.height_px:.0f}" role="img" '
        f'aria-label={quoteattr(title or "container")} font-family="DejaVu Sans, Helvetica, Arial, sans-serif">',
        '<rect width="100%" height="100%" fill="#ffffff"/>',
    ]
    if title:
        out.append(f'<text x="12" y="22" font-size="16" fill="#222">{escape(title)}</text>')
    out.append("<defs>")
    out.extend(_box_group(b, proj) for b in sorted(boxes, key=lambda b: b.seq))
    drawing = []
    for n, piece in enumerate(painter_order(boxes)):
        ref = f"#box-{boxes[piece.index].seq}"
        if piece.whole:
            drawing.append(f'<use href="{ref}" xlink:href="{ref}"/>')
        else:
            out.append(f'<clipPath id="piece-{n}"><polygon points="{_outline(piece, proj)}"/></clipPath>')
            drawing.append(f'<use href="{ref}" xlink:href="{ref}" clip-path="url(#piece-{n})"/>')
    out.append("</defs>")
    # the back walls and the floor, under everything
    walls = [
        [(0, 0, 0), (length, 0, 0), (length, width, 0), (0, width, 0)],
        [(0, 0, 0), (0, width, 0), (0, width, height), (0, 0, height)],
        [(0, 0, 0), (length, 0, 0), (length, 0, height), (0, 0, height)],
    ]
    out.append('<g class="container" fill="#eef0f3" stroke="#8a929c" stroke-width="1">')
    out.extend(f'<polygon points="{proj.polygon(w)}"/>' for w in walls)
    out.append("</g>")
    out.append('<g class="drawing">')
    out.extend(drawing)
    out.append("</g>")
    out.append(_front_edges_and_sides(container, proj, side_labels))
    out.append("</svg>")
    return "\n".join(out) + "\n"


def _outline(piece: Piece, proj: _Projection) -> str:
    """The piece's outline on screen: the convex hull of its eight projected corners (monotone chain)."""
    points = sorted({proj.point(x, y, z) for x in (piece.lo[0], piece.hi[0]) for y in (piece.lo[1], piece.hi[1])
                     for z in (piece.lo[2], piece.hi[2])})

    def cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    hull: list[tuple[float, float]] = []
    for sweep in (points, points[::-1]):
        chain: list[tuple[float, float]] = []
        for p in sweep:
            while len(chain) >= 2 and cross(chain[-2], chain[-1], p) <= 0:
                chain.pop()
            chain.append(p)
        hull.extend(chain[:-1])
    return " ".join(f"{x:.1f},{y:.1f}" for x, y in hull)


def _box_group(b: DrawnBox, proj: _Projection) -> str:
    colour = box_colour(b.seq)
    top, front, side = _faces(b)
    p = b.at
    label = f"#{b.seq} {b.box_id} at ({p.x}, {p.y}, {p.z}) size {p.dx}×{p.dy}×{p.dz}"
    cx, cy = proj.point(p.x + p.dx / 2, p.y + p.dy / 2, p.z + p.dz)
    font = min(max(min(p.dx, p.dy) * proj.scale * 0.45, 5.0), 16.0)
    return (
        f'<g class="box" id="box-{b.seq}" data-seq="{b.seq}" data-box-id={quoteattr(b.box_id)} stroke="#333" '
        'stroke-width="0.6" stroke-linejoin="round">'
        f"<title>{escape(label)}</title>"
        f'<polygon points="{proj.polygon(top)}" fill="{_shade(colour, 0.72)}"/>'
        f'<polygon points="{proj.polygon(front)}" fill="{colour}"/>'
        f'<polygon points="{proj.polygon(side)}" fill="{_shade(colour, 0.45)}"/>'
        f'<text x="{cx:.1f}" y="{cy:.1f}" font-size="{font:.1f}" text-anchor="middle" dominant-baseline="central" '
        f'fill="#111" stroke="none">{b.seq}</text>'
        "</g>"
    )


def _front_edges_and_sides(
    container: ContainerSpec, proj: _Projection, side_labels: tuple[str, str, str] | None
) -> str:
    """The three container edges nearest the viewer, over the boxes, and the side lengths beside the floor."""
    length, width, height = container.length, container.width, container.height
    labels = side_labels or (str(length), str(width), str(height))
    near = (length, width, height)
    ends = [(0, width, height), (length, 0, height), (length, width, 0)]
    parts = ['<g class="outline" stroke="#5b636d" stroke-width="1.2" stroke-dasharray="5 4" fill="none">']
    for end in ends:
        (x0, y0), (x1, y1) = proj.point(*near), proj.point(*end)
        parts.append(f'<line x1="{x0:.1f}" y1="{y0:.1f}" x2="{x1:.1f}" y2="{y1:.1f}"/>')
    parts.append("</g>")
    centre = proj.point(length / 2, width / 2, height / 2)
    parts.append('<g class="dimensions" font-size="13" fill="#333" text-anchor="middle">')
    # each side's length beside the outer edge that shows it, written along that edge, outside the container
    edges = (
        ("length", labels[0], (0, width, 0), (length, width, 0)),
        ("width", labels[1], (length, 0, 0), (length, width, 0)),
        ("height", labels[2], (length, 0, 0), (length, 0, height)),
    )
    for name, value, start, end in edges:
        (x0, y0), (x1, y1) = proj.point(*start), proj.point(*end)
        if x1 < x0 or (x1 == x0 and y1 > y0):  # read left to right, bottom to top
            x0, y0, x1, y1 = x1, y1, x0, y0
        norm = math.hypot(x1 - x0, y1 - y0)
        ux, uy = (x1 - x0) / norm, (y1 - y0) / norm
        mx, my = (x0 + x1) / 2, (y0 + y1) / 2
        nx, ny = -uy, ux
        if nx * (mx - centre[0]) + ny * (my - centre[1]) < 0:
            nx, ny = -nx, -ny
        tx, ty = mx + 16 * nx, my + 16 * ny
        angle = math.degrees(math.atan2(uy, ux))
        parts.append(
            f'<text x="{tx:.1f}" y="{ty:.1f}" dominant-baseline="central" '
            f'transform="rotate({angle:.1f} {tx:.1f} {ty:.1f})">{name} {escape(value)}</text>'
        )
    parts.append("</g>")
    return "".join(parts)
