"""Placement policies, one per file, all behind `Policy.choose(state, box)`.

The heuristics are listed in HEURISTICS; PackMan (packman.py) is served from the model registry
(models.py) and reads its input from features.py, which training shares. POLICY_NAMES is every name
a shipment may give.
"""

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

FORECAST: Final = "forecast"
"""feature_score following a plan for the rest of a repeated flow (service/planning/forecast.py: it plans
with the block builder, a layer above this one; imported only where it is served)."""

DEFAULT_POLICY: Final = FORECAST
"""The policy a shipment gets when it names none: forecast, which is feature_score's decision wherever
its gate does not admit the flow (several containers, container types, boxes that do not repeat)."""

PACKMAN = "packman"
"""The model-based policy (packman.py), served from the ModelRegistry; imported only where it is served."""

POLICY_NAMES: tuple[str, ...] = (*HEURISTICS, FORECAST, PACKMAN)
"""Every policy a shipment may name: the API's `policy` values and /v1/policies list exactly these."""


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
    "FORECAST",
    "HEURISTICS",
    "PACKMAN",
    "POLICY_NAMES",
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
