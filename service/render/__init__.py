"""Pictures of containers: the colour of each box, a painter's order for non-overlapping boxes, and the
isometric SVG drawing. Pure functions over the engine's value types; no web framework, no I/O."""

from .svg import DrawnBox, Piece, box_colour, painter_order, render_container_svg

__all__ = ["DrawnBox", "Piece", "box_colour", "painter_order", "render_container_svg"]
