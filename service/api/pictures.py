"""What the pictures show, from a shipment's snapshot: the SVG of one container, the viewer page's data.

Decisions where the issue is silent:
- Containers are numbered from 0, as in placements. `c` must name a container the shipment has opened
  (else 404); `upto` counts placements of the whole shipment, 0 to boxes_placed (else 422), and a container
  opened after placement `upto` is drawn empty.
- The SVG's title names the shipment (its reference, else its id), the container, its boxes and fill.
"""

from __future__ import annotations

from typing import Any

from service.packing import Snapshot
from service.render import DrawnBox, box_colour, render_container_svg
from service.store import PlacementRow

from .problems import Problem, ProblemType


def _placed(snap: Snapshot, upto: int | None) -> tuple[PlacementRow, ...]:
    if upto is None:
        return snap.placements
    if upto > snap.boxes_placed:
        raise Problem(
            ProblemType.INVALID_INPUT, f"upto must be at most the {snap.boxes_placed} placements made, got {upto}"
        )
    return tuple(r for r in snap.placements if r.seq <= upto)


def container_svg(snap: Snapshot, container: int, upto: int | None) -> str:
    """The SVG of container `container` after the first `upto` placements (all of them if None)."""
    if container >= snap.containers_used:
        opened = (
            f"containers 0 to {snap.containers_used - 1}" if snap.containers_used else "no container yet"
        )
        raise Problem(ProblemType.NOT_FOUND, f"no container {container}: the shipment has opened {opened}")
    rows = [r for r in _placed(snap, upto) if r.placement.container == container]
    boxes = [DrawnBox(r.seq, r.box_id, r.placement) for r in rows]
    spec = snap.spec_of(container)
    fill = sum(b.at.volume for b in boxes) / spec.volume
    name = snap.row.reference or snap.row.id
    after = f", after placement {upto}" if upto is not None else ""
    kind = f" ({spec.name})" if snap.kinds else ""
    title = f"{name}: container {container}{kind}, {len(boxes)} boxes, fill {100 * fill:.1f} %{after}"
    grid = snap.row.grid
    # the sides as the shipment measures them (the drawing itself is in cells)
    labels = None if grid.is_centimetre_cells else tuple(
        f"{grid.measure(cells)} {grid.unit}" for cells in (spec.length, spec.width, spec.height))
    return render_container_svg(spec, boxes, title=title, side_labels=labels)  # type: ignore[arg-type]


def viewer_model(snap: Snapshot) -> dict[str, Any]:
    """The viewer page's data: the container type, how many are open, every placement with its colour."""
    c = snap.row.container
    return {
        "id": snap.row.id,
        "reference": snap.row.reference,
        "container": {"length": c.length, "width": c.width, "height": c.height},
        "containers_used": snap.containers_used,
        # per container its type's size and name, where the shipment has several types (the viewer
        # draws each container at its type's size; "container" is the largest, the spacing between them)
        "container_kinds": [
            {"name": t.name, "length": t.length, "width": t.width, "height": t.height}
            for t in (snap.spec_of(c) for c in range(len(snap.kinds)))
        ],
        "placements": [
            {
                "seq": r.seq,
                "box_id": r.box_id,
                "container": r.placement.container,
                "position": [r.placement.x, r.placement.y, r.placement.z],
                "extent": [r.placement.dx, r.placement.dy, r.placement.dz],
                "orientation": r.placement.orientation,
                "colour": box_colour(r.seq),
            }
            for r in snap.placements
        ],
    }
