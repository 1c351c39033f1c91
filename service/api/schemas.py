"""Request and response bodies of the v1 contract (issue 3). Sizes in the shipment's unit.

Decisions where the contract is silent:
- Sizes (container and box sides) are JSON numbers > 0 in the shipment's `unit` (default cm),
  decimals allowed; the engine's grid cells come from them by the shipment's `resolution`
  (service.engine.units: a box rounded up, a container down). A number with no fractional part
  (839.0) is that integer, so it is echoed back as 839; "839", true, NaN and infinities are refused
  (422), so a client's encoding bug is not guessed at.
- Counts (max_containers) are integers: 16.0 is 16, 16.5 is refused.
- Unknown fields are refused (422): a typo such as "vertcal" must not silently mean "all three".
- `box_id`, `reference` and `model` are Unicode text without control characters (C0, DEL, C1: the
  schema's `pattern`, PRINTABLE) and without lone surrogates (not text at all); box_id 1-128
  characters, reference up to 256. (Before: str.isprintable, which no schema pattern can state.)
- `vertical` lists 1-3 dimension names; repeats collapse; the stored order is canonical
  (length, width, height), so ["height", "length"] and ["length", "height"] are the same box.
- The names a field may take are spelled once, where they are defined: policies in
  service.policies.POLICY_NAMES, supports in service.engine.SUPPORT_NAMES, dimensions in DIMENSIONS.
- `model` is only for policy "packman"; with it null the registry's default model is used, and
  the shipment records the resolved model id (the model version is pinned per shipment).
- Weights are kilograms, finite numbers (NaN and Infinity, which Python's JSON reader accepts, are
  refused) up to MAX_KG: a box's `weight` >= 0 (absent: 0, weightless), its `max_load` >= 0 (absent:
  unlimited), `fragile: true` = max_load 0 (it wins over a max_load sent with it: the schema cannot say
  "not both", and a fragile mark is the safer reading), a container's `max_weight` > 0 (absent: no limit).
- The configurable upper limits (side, cells, max_containers) are checked by the API layer
  (service.api.limits) and patched into the OpenAPI schema, not fixed here.
"""

from __future__ import annotations

import re
from datetime import datetime
from typing import TYPE_CHECKING, Annotated, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, WithJsonSchema, field_validator

from service.engine import DIMENSIONS, SUPPORT_NAMES, UNITS, Support
from service.policies import DEFAULT_POLICY, POLICY_NAMES


def _integral(value: object) -> object:
    """839.0 -> 839: a float with no fractional part is that integer (JSON Schema's `integer`)."""
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


StrictPositive = Annotated[int, Field(strict=True, ge=1), BeforeValidator(_integral)]
Measure = Annotated[
    Annotated[int, Field(strict=True)] | Annotated[float, Field(strict=True, allow_inf_nan=False)],
    Field(gt=0),
    BeforeValidator(_integral),
    # one JSON Schema type for what is one kind of value (an int is kept an int only to echo it as sent)
    WithJsonSchema({"type": "number", "exclusiveMinimum": 0}),
]
"""A length in the shipment's unit: a finite number > 0."""
MAX_KG = 1_000_000.0
"""The largest weight, max_load or payload taken, kg (1000 t): sums of them stay far from overflowing."""
Kilograms = Annotated[float, Field(strict=True, ge=0, le=MAX_KG, allow_inf_nan=False)]
"""A weight in kg: finite, 0..MAX_KG."""

PRINTABLE = r"^[^\x00-\x1f\x7f-\x9f]*$"
"""The schema's pattern of box_id, reference and model: no control characters."""
_REFUSED = re.compile(r"[\x00-\x1f\x7f-\x9f\ud800-\udfff]")
"""What the validators refuse: PRINTABLE's control characters, and lone surrogates (not text)."""
if TYPE_CHECKING:  # the values are the tuples below; to a type checker each is a str
    PolicyName = str
    SupportName = str
    Dimension = str
    UnitName = str
else:
    PolicyName = Literal[POLICY_NAMES]
    SupportName = Literal[SUPPORT_NAMES]
    Dimension = Literal[DIMENSIONS]
    UnitName = Literal[UNITS]


def _printable(value: str | None, what: str) -> str | None:
    if value is not None and _REFUSED.search(value):
        raise ValueError(f"{what} must not hold control characters")
    return value


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Size(_Strict):
    """A cuboid's sides in the shipment's unit: length along x, width along y, height along z."""

    length: Measure
    width: Measure
    height: Measure


class Cells(BaseModel):
    """A cuboid's sides in grid cells: length along x, width along y, height along z."""

    length: int
    width: int
    height: int


MAX_TYPES = 16
"""Container types one shipment may list."""
Payload = Annotated[float, Field(strict=True, gt=0, le=MAX_KG, allow_inf_nan=False)]
TypeName = Annotated[str, Field(min_length=1, max_length=64, json_schema_extra={"pattern": PRINTABLE})]


class ContainerTypeIn(_Strict):
    """One container type a shipment may open containers of (a carton, a pallet, a truck)."""

    name: TypeName
    length: Measure
    width: Measure
    height: Measure
    """Its inside, in the shipment's unit (rounded down to whole cells, as a single container is)."""
    max_weight: Payload | None = None
    """Its payload, kg; null: no limit."""
    cost: Annotated[float, Field(strict=True, ge=0, le=1e12, allow_inf_nan=False)]
    """What one container of this type costs (any unit, the same for every type)."""

    @field_validator("name")
    @classmethod
    def _name_printable(cls, v: str) -> str:
        checked = _printable(v, "container type name")
        assert checked is not None
        return checked


class ContainerTypeOut(BaseModel):
    name: str
    length: float | int
    width: float | int
    height: float | int
    """Its sides in the shipment's unit, as its grid has them (each rounded down to whole cells)."""
    cells: Cells
    max_weight: float | None
    cost: float


class ShipmentCreate(_Strict):
    # one of the two is required (a body with neither is answered as before container_types existed:
    # "container: Field required"); the schema says so, so that generated clients and fuzzers know
    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "anyOf": [
                {"required": ["container"], "properties": {"container": {"type": "object"}}},
                {"required": ["container_types"], "properties": {"container_types": {"type": "array"}}},
            ]
        },
    )

    container: Size | None = None
    """The one container type, its inside in `unit` (its grid: each side / resolution, rounded down); or
    `container_types`."""
    container_types: Annotated[list[ContainerTypeIn], Field(min_length=2, max_length=MAX_TYPES)] | None = None
    """Several container types (2-16, distinct names), instead of `container`: each new container takes the
    cheapest type that holds the box that opens it (ties: the larger volume, then the earlier listed), or
    the type `container_sequence` declares for it."""
    container_sequence: Annotated[list[TypeName], Field(max_length=1024)] | None = None
    """Type names of the first containers, in order (with container_types); the rule above after it."""
    unit: UnitName = "cm"
    """What every size of this shipment is measured in: "cm", "mm" or "in"."""
    resolution: Measure | None = None
    """The grid cell's side, in `unit` (null: 1 cm, i.e. 10 for mm, 0.3937... for in). Boxes are
    rounded up to whole cells, containers down; finer cells decide slower (see the README)."""
    max_weight: Payload | None = None
    """The container's payload, kg: a box that would take a container's load of boxes over it goes
    elsewhere; null: no limit."""
    max_containers: StrictPositive = 16
    policy: PolicyName = DEFAULT_POLICY
    support: SupportName = Support.CORNERS.label
    model: Annotated[str, Field(min_length=1, max_length=128, json_schema_extra={"pattern": PRINTABLE})] | None = None
    reference: Annotated[str, Field(max_length=256, json_schema_extra={"pattern": PRINTABLE})] | None = None

    @field_validator("model")
    @classmethod
    def _model_printable(cls, v: str | None) -> str | None:
        return _printable(v, "model")

    @field_validator("reference")
    @classmethod
    def _reference_printable(cls, v: str | None) -> str | None:
        return _printable(v, "reference")


MAX_UPCOMING = 32
"""Upcoming boxes a placement or a pick may describe."""
MAX_BUFFER = 32
"""Buffered boxes a pick may choose among."""


class UpcomingBox(_Strict):
    """A box that will come later, in arrival order: information for the decision, not placed."""

    size: Size
    vertical: Annotated[list[Dimension], Field(min_length=1, max_length=3)] = list(DIMENSIONS)
    weight: Kilograms | None = None
    """kg; null: weightless (it loads no box under it and no payload)."""
    max_load: Kilograms | None = None
    """kg the box may carry on its top, directly and through the boxes stacked on it; null: unlimited."""
    fragile: Annotated[bool, Field(strict=True)] = False
    """True: nothing with a weight may rest on it (max_load 0, whatever max_load says)."""


class BoxIn(UpcomingBox):
    """A box to place, named by the client's box_id (idempotency key)."""

    box_id: Annotated[str, Field(min_length=1, max_length=128, json_schema_extra={"pattern": PRINTABLE})]

    @field_validator("box_id")
    @classmethod
    def _box_id_printable(cls, v: str) -> str:
        checked = _printable(v, "box_id")
        assert checked is not None
        return checked


Upcoming = Annotated[list[UpcomingBox], Field(max_length=MAX_UPCOMING)]


class PlacementCreate(BoxIn):
    upcoming: Upcoming = []
    """The next boxes in arrival order (0-32), which the decision may look ahead to; not placed."""


class PickCreate(_Strict):
    boxes: Annotated[list[BoxIn], Field(min_length=1, max_length=MAX_BUFFER)]
    """The buffer: the boxes within reach (1-32, distinct box_ids); the service places one of them."""
    upcoming: Upcoming = []
    """The boxes that will join the buffer later, in arrival order; not placed."""

    @field_validator("boxes")
    @classmethod
    def _distinct_ids(cls, v: list[BoxIn]) -> list[BoxIn]:
        return _distinct(v)


MAX_ORDER = 5000
"""Boxes one order may hold."""


def _distinct(v: list[BoxIn]) -> list[BoxIn]:
    seen: set[str] = set()
    for b in v:
        if b.box_id in seen:
            raise ValueError(f"box_id {b.box_id!r} is listed twice")
        seen.add(b.box_id)
    return v


class OrderCreate(_Strict):
    boxes: Annotated[list[BoxIn], Field(min_length=1, max_length=MAX_ORDER)]
    """The whole order (1-5000 boxes, distinct box_ids)."""
    sequence: Literal["given", "free"] = "given"
    """"given": loaded in the listed order, each decision seeing the rest of the list; "free": the
    service chooses the loading order too."""
    dry_run: Annotated[bool, Field(strict=True)] = False
    """True: answer the plan (a quote) and store nothing."""

    @field_validator("boxes")
    @classmethod
    def _distinct_ids(cls, v: list[BoxIn]) -> list[BoxIn]:
        return _distinct(v)


class Point(BaseModel):
    x: int
    y: int
    z: int


class PointInUnit(BaseModel):
    x: float | int
    y: float | int
    z: float | int


class InUnit(BaseModel):
    """A placement measured in the shipment's unit: grid cells x resolution."""

    unit: str
    position: PointInUnit
    """Minimum corner of the box's cells."""
    extent: PointInUnit
    """The cells the box occupies along x, y, z (the box rounded up to whole cells: at least its size)."""
class Point3(BaseModel):
    """A point in cells that need not lie on the grid (a centre of gravity)."""

    x: float
    y: float
    z: float


class PlacementOut(BaseModel):
    box_id: str
    seq: int
    """1, 2, 3, ... in the order the shipment's boxes were placed."""
    container: int
    """0-based index of the container, opened in order."""
    position: Point
    """Minimum corner of the box, grid cells."""
    extent: Point
    """Box extent along x, y, z after rotation, grid cells."""
    orientation: str
    """Which box dimension lies along x, y, z: "wlh" = width along x, length along y, height up."""
    score: float | None
    """The policy's score for this choice (WallE's stability score); null for the baselines."""
    in_unit: InUnit
    """position and extent in the shipment's unit (the same numbers as above for 1 cm cells in cm)."""
    container_type: str | None = None
    """The name of its container's type (several types; else null)."""


class OrderOut(BaseModel):
    placements: list[PlacementOut]
    """In loading order: every box rests only on boxes listed before it."""
    unplaced: list[str]
    """box_ids that fit nowhere (max_containers reached), in the order's listed order."""
    containers_used: int
    """Containers the shipment uses once the order is loaded."""
    fill: float
    """Packed volume / (containers_used x container volume) once the order is loaded."""
    cost: float | None = None
    """What the shipment's containers cost once the order is loaded (several types; else null)."""


class _ShipmentFacts(BaseModel):
    """What a shipment is: the fields a listing and a full answer share."""

    id: str
    reference: str | None
    container: Size
    """As created, in `unit`."""
    unit: str
    resolution: float | int
    """The grid cell's side, in `unit`."""
    container_cells: Cells
    """The container's grid: each side / resolution, rounded down. Positions and extents are in these cells."""
    max_weight: float | None = None
    """The container's payload, kg; null: no limit."""
    container_types: list[ContainerTypeOut] = []
    """The container types, where the shipment has several (then `container` is the largest length,
    width and height over them)."""
    container_sequence: list[str] = []
    max_containers: int
    policy: str
    model: str | None
    support: str


class ContainerLoadOut(BaseModel):
    container: int
    """0-based index, as in placements."""
    weight: float
    """kg of boxes in it."""
    centre_of_gravity: Point3 | None
    """Where its weight is centred, cells from its origin corner (x along length, y width, z up);
    null when it holds no weight."""


class ShipmentOut(_ShipmentFacts):
    containers_used: int
    boxes_placed: int
    fill: float
    """Packed box volume / (containers used x container volume); 0 before the first box."""
    loads: list[ContainerLoadOut] = []
    """Each open container's weight and centre of gravity; empty when no box has a weight and the
    container no max_weight."""
    container_kinds: list[str] = []
    """Each open container's type name, in container order (several types; else empty)."""
    cost: float | None = None
    """What the open containers cost by their types (several types; else null)."""
    closed: bool
    created_at: datetime


class ShipmentDetail(ShipmentOut):
    placements: list[PlacementOut]


class ShipmentSummary(_ShipmentFacts):
    """A shipment as listed: what it is, not its counts (GET /v1/shipments/{id} has those)."""

    closed: bool
    created_at: datetime


class ShipmentList(BaseModel):
    shipments: list[ShipmentSummary]
    """Newest first."""
    next_cursor: str | None
    """Pass as `cursor` for the next page; null on the last page."""


class ModelInfo(BaseModel):
    id: str
    ok: bool
    error: str | None
    sha256: str | None
    version: str | None
    created: str | None


class PolicyInfo(BaseModel):
    name: str
    available: bool
    detail: str | None = None


class PoliciesOut(BaseModel):
    policies: list[PolicyInfo]
    default_model: str | None
    models: list[ModelInfo]


class Health(BaseModel):
    status: Literal["ok", "unavailable"]
    checks: dict[str, bool]
    reasons: dict[str, str]
    """Why each failed check failed (empty when ready)."""
    models: list[ModelInfo]
