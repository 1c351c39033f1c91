"""Placement policies, one per file, all behind `Policy.choose(state, box)`."""

from __future__ import annotations

from typing import Any, Final

from .base import Policy
from .column_building import ColumnBuilding
from .dbl import DeepestBottomLeft
from .first_fit import FirstFit
from .floor_building import FloorBuilding
from .hm import HeightmapMinimisation
from .scored import FeatureScore
from .walle import DEFAULT_ALPHAS, WallE, WallESeed

HEURISTICS: dict[str, type[Any]] = {
    "first_fit": FirstFit,
    "floor_building": FloorBuilding,
    "column_building": ColumnBuilding,
    "walle": WallE,
    "walle_seed": WallESeed,
    "dbl": DeepestBottomLeft,
    "hm": HeightmapMinimisation,
    "feature_score": FeatureScore,
}
"""The model-free policies by name."""

DEFAULT_POLICY: Final = "feature_score"
"""The policy a shipment gets when it names none."""


def make_policy(name: str, **options: Any) -> Policy:
    """A heuristic policy by name (options go to its constructor, e.g. WallE(search="cells"))."""
    try:
        cls = HEURISTICS[name]
    except KeyError:
        raise ValueError(f"unknown policy {name!r}; known: {', '.join(HEURISTICS)}") from None
    policy: Policy = cls(**options)
    return policy


__all__ = [
    "DEFAULT_ALPHAS",
    "DEFAULT_POLICY",
    "HEURISTICS",
    "ColumnBuilding",
    "DeepestBottomLeft",
    "FeatureScore",
    "FirstFit",
    "FloorBuilding",
    "HeightmapMinimisation",
    "Policy",
    "WallE",
    "WallESeed",
    "make_policy",
]
