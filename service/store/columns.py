"""The tables, described once, and the row <-> tuple codecs shared by both backends.

SHIPMENTS and PLACEMENTS list every column with its kind, nullability and checks, the keys and the
indexes; IDEMPOTENCY_KEYS (POST /v1/shipments retries) and RATE_BUCKETS (the per-tenant placement
token buckets) likewise;
each backend's Dialect turns them into its DDL (and PostgreSQL its parameter casts), so a column
is added or changed here and nowhere else. Every field is its own column (no pickles, no JSON
blobs). Both backends use the same column names and order; only the representation of created_at
(SQLite: ISO-8601 text, PostgreSQL: timestamptz) and of closed (SQLite: 0/1, PostgreSQL: boolean)
differ, and created_at is the last column of both tables so a backend can convert it in one place.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from service.engine import SUPPORT_NAMES, UNITS, ContainerSpec, Grid, Placement

from .rows import PlacementRow, ShipmentPage, ShipmentRow, decode_vertical, encode_vertical


@dataclass(frozen=True)
class Column:
    name: str
    kind: str
    """One of KINDS; each backend's Dialect names its SQL type."""
    nullable: bool = False
    check: str | None = None
    """A condition on the column's value, after its name: ">= 1" -> CHECK (name >= 1)."""
    primary_key: bool = False
    references: str | None = None
    """"table (column)": a foreign key, ON DELETE CASCADE."""
    default: str | None = None
    """An SQL literal, the column's DEFAULT."""
    added: bool = False
    """Added after the table's first release: a store created before gains it (ALTER TABLE ... ADD
    COLUMN, see added_columns), old rows taking `default` (NULL where nullable and no default)."""

    def __post_init__(self) -> None:
        if self.added and not self.nullable and self.default is None:
            raise ValueError(f"column {self.name} is added to existing tables: it needs a default or NULL")


@dataclass(frozen=True)
class Key:
    """A table constraint over several columns; `name` is used where the backend names constraints."""

    name: str
    kind: str  # "PRIMARY KEY" or "UNIQUE"
    columns: tuple[str, ...]


@dataclass(frozen=True)
class Index:
    """A secondary index; `columns` may carry " DESC"."""

    name: str
    columns: tuple[str, ...]


@dataclass(frozen=True)
class Table:
    name: str
    columns: tuple[Column, ...]
    keys: tuple[Key, ...] = ()
    indexes: tuple[Index, ...] = ()

    @property
    def column_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.columns)


KINDS = ("text", "int", "float", "bool", "time")


def _positive(name: str) -> Column:
    return Column(name, "int", check=">= 1")


SHIPMENTS = Table(
    "shipments",
    (
        Column("id", "text", primary_key=True),
        Column("tenant", "text"),
        Column("reference", "text", nullable=True),
        _positive("container_length"),
        _positive("container_width"),
        _positive("container_height"),
        _positive("max_containers"),
        Column("policy", "text"),
        Column("model", "text", nullable=True),
        Column("support", "text", check="IN (" + ", ".join(f"'{name}'" for name in SUPPORT_NAMES) + ")"),
        Column("closed", "bool"),
        # units (added later: old rows are 1 cm cells, their size in cm is their cells)
        Column("unit", "text", check="IN (" + ", ".join(f"'{u}'" for u in UNITS) + ")", default="'cm'", added=True),
        Column("resolution", "float", check="> 0", default="1.0", added=True),
        Column("container_length_in_unit", "float", nullable=True, added=True),
        Column("container_width_in_unit", "float", nullable=True, added=True),
        Column("container_height_in_unit", "float", nullable=True, added=True),
        # the container's payload, kg; NULL: no limit (and the rows of a database from before weights)
        Column("max_weight", "float", nullable=True, check="> 0", added=True),
        # how many rows of container_types the shipment has; NULL: one container type, the columns above
        Column("container_types", "int", nullable=True, check=">= 2", added=True),
        # the declared types of its first containers, positions in container_types, comma-joined; NULL: none
        Column("container_sequence", "text", nullable=True, added=True),
        Column("created_at", "time"),
    ),
    indexes=(
        # GET /v1/shipments: a tenant's shipments newest first, with or without a reference
        Index("shipments_tenant_created", ("tenant", "created_at DESC", "id DESC")),
        Index("shipments_tenant_reference", ("tenant", "reference", "created_at DESC", "id DESC")),
    ),
)

PLACEMENTS = Table(
    "placements",
    (
        Column("shipment_id", "text", references="shipments (id)"),
        _positive("seq"),
        Column("box_id", "text"),
        Column("box_length", "int"),
        Column("box_width", "int"),
        Column("box_height", "int"),
        Column("vertical", "text"),
        Column("container", "int"),
        Column("x", "int"),
        Column("y", "int"),
        Column("z", "int"),
        Column("dx", "int"),
        Column("dy", "int"),
        Column("dz", "int"),
        Column("orientation", "text"),
        Column("score", "float", nullable=True),
        # kg; NULL (rows from before weights) reads as 0, weightless
        Column("box_weight", "float", nullable=True, check=">= 0", added=True),
        # kg the box may carry; NULL: unlimited
        Column("box_max_load", "float", nullable=True, check=">= 0", added=True),
        # the type (position in container_types) of the container this box is in; NULL: one type
        Column("container_type", "int", nullable=True, check=">= 0", added=True),
        Column("created_at", "time"),
    ),
    keys=(
        Key("placements_seq_key", "PRIMARY KEY", ("shipment_id", "seq")),
        Key("placements_box_key", "UNIQUE", ("shipment_id", "box_id")),
    ),
)

CONTAINER_TYPES = Table(
    "container_types",
    (
        Column("shipment_id", "text", references="shipments (id)"),
        Column("position", "int", check=">= 0"),
        Column("name", "text"),
        _positive("length"),
        _positive("width"),
        _positive("height"),
        Column("max_weight", "float", nullable=True, check="> 0"),
        Column("cost", "float", check=">= 0"),
    ),
    keys=(Key("container_types_pkey", "PRIMARY KEY", ("shipment_id", "position")),),
)
"""The container types a shipment chooses among (only where it has several), in the listed order."""
CONTAINER_TYPE_COLUMNS = CONTAINER_TYPES.column_names

IDEMPOTENCY_KEYS = Table(
    "idempotency_keys",
    (
        Column("tenant", "text"),
        Column("idempotency_key", "text"),
        # sha256 of the request as understood (see service/api/shipments.py)
        Column("fingerprint", "text"),
        Column("shipment_id", "text", references="shipments (id)"),
        Column("created_at", "time"),
    ),
    keys=(Key("idempotency_keys_pkey", "PRIMARY KEY", ("tenant", "idempotency_key")),),
    indexes=(Index("idempotency_keys_shipment", ("shipment_id",)),),  # the cascade of a shipment's delete
)
"""Idempotency-Key of POST /v1/shipments -> the shipment it created; a key goes with its shipment."""

RATE_BUCKETS = Table(
    "rate_buckets",
    (
        Column("tenant", "text", primary_key=True),
        Column("tokens", "float"),
        # seconds since the epoch of the last grant (PostgreSQL: the server clock)
        Column("updated", "float"),
    ),
)
"""One token bucket of placements per tenant, shared by every worker and replica of the store."""

TABLES = (SHIPMENTS, PLACEMENTS, CONTAINER_TYPES, IDEMPOTENCY_KEYS, RATE_BUCKETS)
"""In creation order (a table after those it references)."""
ADDED_COLUMNS: tuple[tuple[Table, Column], ...] = tuple((t, c) for t in TABLES for c in t.columns if c.added)
"""The columns a database created before them lacks; each backend adds them when it starts."""

SHIPMENT_COLUMNS = SHIPMENTS.column_names
PLACEMENT_COLUMNS = PLACEMENTS.column_names


@dataclass(frozen=True)
class Dialect:
    """How one backend spells the tables."""

    types: Mapping[str, str]
    """Column kind -> SQL type."""
    checks: Mapping[str, str] = field(default_factory=dict)
    """Column kind -> a CHECK condition every column of that kind gets (e.g. 0/1 for a bool stored as integer)."""
    table_options: Mapping[str, str] = field(default_factory=dict)
    """Table name -> what follows its closing parenthesis (e.g. "STRICT")."""
    named_keys: bool = False
    """Whether table constraints carry their Key.name."""

    def column_sql(self, column: Column, qualifier: str) -> str:
        parts = [column.name, self.types[column.kind]]
        if column.primary_key:
            parts.append("PRIMARY KEY")
        elif not column.nullable:
            parts.append("NOT NULL")
        if column.references:
            parts.append(f"REFERENCES {qualifier}{column.references} ON DELETE CASCADE")
        if column.default is not None:
            parts.append(f"DEFAULT {column.default}")
        check = column.check or self.checks.get(column.kind)
        if check:
            parts.append(f"CHECK ({column.name} {check})")
        return " ".join(parts)

    def create_table(self, table: Table, qualifier: str = "") -> str:
        """CREATE TABLE IF NOT EXISTS for `table`; `qualifier` ("schema".) prefixes every table name."""
        lines = [self.column_sql(c, qualifier) for c in table.columns]
        for key in table.keys:
            named = f"CONSTRAINT {key.name} " if self.named_keys else ""
            lines.append(f"{named}{key.kind} ({', '.join(key.columns)})")
        options = self.table_options.get(table.name)
        body = ",\n".join(f"    {line}" for line in lines)
        return f"CREATE TABLE IF NOT EXISTS {qualifier}{table.name} (\n{body}\n){' ' + options if options else ''};"

    def create_index(self, table: Table, index: Index, qualifier: str = "") -> str:
        return f"CREATE INDEX IF NOT EXISTS {index.name} ON {qualifier}{table.name} ({', '.join(index.columns)});"

    def add_column(self, table: Table, column: Column, qualifier: str = "", if_not_exists: bool = False) -> str:
        """ALTER TABLE ... ADD COLUMN for a column a store created by an earlier release lacks."""
        guard = "IF NOT EXISTS " if if_not_exists else ""
        return f"ALTER TABLE {qualifier}{table.name} ADD COLUMN {guard}{self.column_sql(column, qualifier)};"

    def create_schema(self, qualifier: str = "") -> str:
        """Every table (TABLES order: shipments first, the others reference it), then the indexes."""
        statements = [self.create_table(t, qualifier) for t in TABLES]
        statements += [self.create_index(t, i, qualifier) for t in TABLES for i in t.indexes]
        return "\n".join(statements)


def shipment_values(row: ShipmentRow) -> tuple[Any, ...]:
    c = row.container
    given = row.container_size
    return (
        row.id,
        row.tenant,
        row.reference,
        c.length,
        c.width,
        c.height,
        row.max_containers,
        row.policy,
        row.model,
        row.support,
        row.closed,
        row.grid.unit,
        float(row.grid.resolution),
        *((None, None, None) if given is None else (float(v) for v in given)),
        c.max_weight,
        len(row.types) if row.types else None,
        ",".join(str(t) for t in row.sequence) if row.sequence else None,
        row.created_at,
    )


def _given(value: float | None) -> int | float | None:
    return None if value is None else int(value) if float(value).is_integer() else float(value)


def shipment_from(values: Sequence[Any]) -> ShipmentRow:
    (
        id_, tenant, reference, length, width, height, max_containers, policy, model, support, closed, unit,
        resolution, given_length, given_width, given_height, max_weight, n_types, sequence, created_at,
    ) = values
    given = (_given(given_length), _given(given_width), _given(given_height))
    return ShipmentRow(
        id=id_,
        tenant=tenant,
        reference=reference,
        container=ContainerSpec(length, width, height, max_weight),
        max_containers=max_containers,
        policy=policy,
        model=model,
        support=support,
        closed=bool(closed),
        created_at=created_at,
        grid=Grid(unit, resolution),
        container_size=None if None in given else given,  # type: ignore[arg-type]
        sequence=tuple(int(t) for t in sequence.split(",")) if sequence else (),
        n_types=n_types or 0,
    )


def type_values(row: ShipmentRow) -> list[tuple[Any, ...]]:
    """The container_types rows of a shipment (none for one type)."""
    return [(row.id, n, t.name, t.length, t.width, t.height, t.max_weight, t.cost) for n, t in enumerate(row.types)]


def with_types(row: ShipmentRow, values: Sequence[Sequence[Any]]) -> ShipmentRow:
    """The shipment with its container_types rows (as type_values makes them, in position order)."""
    types = tuple(ContainerSpec(length, width, height, max_weight, name, cost)
                  for _, _, name, length, width, height, max_weight, cost in values)
    if len(types) != row.n_types:
        raise ValueError(f"shipment {row.id} has {len(types)} container types stored, not {row.n_types}")
    return dataclasses.replace(row, types=types)


def with_types_of(rows: Sequence[ShipmentRow], values: Sequence[Sequence[Any]]) -> list[ShipmentRow]:
    """Each shipment of a page with its container types, from one read of the container_types rows of
    all of them (in shipment, then position order): the page costs one query more, not one per row."""
    by_shipment: dict[str, list[Sequence[Any]]] = {}
    for v in values:
        by_shipment.setdefault(v[0], []).append(v)
    return [with_types(r, by_shipment.get(r.id, [])) if r.n_types else r for r in rows]


def placement_values(row: PlacementRow) -> tuple[Any, ...]:
    p = row.placement
    # int()/float() because policies may hand over numpy scalars, which the drivers do not all bind
    return (
        row.shipment_id,
        row.seq,
        row.box_id,
        *(int(side) for side in row.size),
        encode_vertical(row.vertical),
        int(p.container),
        int(p.x),
        int(p.y),
        int(p.z),
        int(p.dx),
        int(p.dy),
        int(p.dz),
        p.orientation,
        None if p.score is None else float(p.score),
        float(row.weight),
        None if row.max_load is None else float(row.max_load),
        row.container_type,
        row.created_at,
    )


def placement_from(values: Sequence[Any]) -> PlacementRow:
    (
        shipment_id, seq, box_id, bl, bw, bh, vertical, c, x, y, z, dx, dy, dz, orientation, score, weight, max_load,
        container_type, created_at,
    ) = values
    return PlacementRow(
        shipment_id=shipment_id,
        seq=seq,
        box_id=box_id,
        size=(bl, bw, bh),
        vertical=decode_vertical(vertical),
        placement=Placement(c, x, y, z, dx, dy, dz, orientation, score),
        created_at=created_at,
        weight=0.0 if weight is None else weight,
        max_load=max_load,
        container_type=container_type,
    )


def page_where(page: ShipmentPage, mark: str, stored: Callable[[Any], Any]) -> tuple[str, list[Any]]:
    """The condition of a listing page over the shipments table and its parameters: `mark` is the
    driver's placeholder, `stored` turns a value (the closed flag, the cursor's created_at) into the
    backend's representation."""
    where = [f"tenant = {mark}"]
    params: list[Any] = [page.tenant]
    if page.reference is not None:
        where.append(f"reference = {mark}")
        params.append(page.reference)
    if page.closed is not None:
        where.append(f"closed = {mark}")
        params.append(stored(page.closed))
    if page.after is not None:
        where.append(f"(created_at, id) < ({mark}, {mark})")
        params += [stored(page.after[0]), page.after[1]]
    return " AND ".join(where), params
