"""Idempotency keys, listing pages, retention purge and token buckets, on both backends (real SQLite
files, real PostgreSQL schemas), including concurrent callers on separate store instances. The
PostgreSQL schema is the module's, so every test names its own tenants."""

from __future__ import annotations

import time
import uuid
from datetime import timedelta

import pytest

from service.engine import ContainerSpec
from service.store import (
    IdempotencyKey,
    IdempotencyKeyConflict,
    QuotaReached,
    ShipmentPage,
    Store,
    open_store,
)
from tests.store.factories import now, placement_row, run_writers, shipment_row

DAY = timedelta(days=1)


@pytest.fixture
def ta() -> str:
    return f"a-{uuid.uuid4().hex[:8]}"


def key(value: str = "k-1", fingerprint: str = "fp-1") -> IdempotencyKey:
    return IdempotencyKey(value, fingerprint, now() - DAY)


def test_a_key_answers_its_first_shipment(store: Store, ta: str) -> None:
    first = shipment_row(ta)
    assert store.create_shipment(first, key()) == first
    again = store.create_shipment(shipment_row(ta), key())
    assert again == first
    with pytest.raises(IdempotencyKeyConflict):
        store.create_shipment(shipment_row(ta), key(fingerprint="fp-2"))
    # keys are per tenant: the same key of another tenant is another shipment
    other = shipment_row(ta + "-b")
    assert store.create_shipment(other, key()) == other
    assert [r.id for r in store.list_shipments(ShipmentPage(ta))] == [first.id]


def test_an_expired_key_or_a_deleted_shipment_frees_the_key(store: Store, ta: str) -> None:
    first = shipment_row(ta)
    store.create_shipment(first, key())
    later = IdempotencyKey("k-1", "fp-2", now() + timedelta(seconds=1))  # everything stored so far expired
    second = shipment_row(ta)
    assert store.create_shipment(second, later) == second
    assert store.delete_shipment(ta, second.id)
    third = shipment_row(ta)
    assert store.create_shipment(third, key(fingerprint="fp-2")) == third


def test_concurrent_creations_with_one_key_make_one_shipment(store_url: str, ta: str) -> None:
    stores = [open_store(store_url, pool_size=4) for _ in range(2)]
    answers: list[str] = []
    try:

        def create(t: int) -> None:
            answers.append(stores[t % 2].create_shipment(shipment_row(ta), key("same")).id)

        assert run_writers(create, threads=8) == []
        listed = stores[0].list_shipments(ShipmentPage(ta))
    finally:
        for s in stores:
            s.close()
    assert len(listed) == 1
    assert answers == [listed[0].id] * 8


def test_the_open_quota_holds_under_concurrent_creation(store_url: str, ta: str) -> None:
    stores = [open_store(store_url, pool_size=4) for _ in range(2)]
    refused: list[int] = []
    try:
        stores[0].create_shipment(shipment_row(ta, closed=True))  # closed ones do not count

        def create(t: int) -> None:
            try:
                stores[t % 2].create_shipment(shipment_row(ta), max_open=3)
            except QuotaReached:
                refused.append(t)

        assert run_writers(create, threads=8) == []
        listed = stores[0].list_shipments(ShipmentPage(ta, closed=False))
        assert len(listed) == 3 and len(refused) == 5
        # a key already used still answers its shipment at the quota
        keyed = stores[0].list_shipments(ShipmentPage(ta))[0]
        stores[0].close_shipment(ta, keyed.id)
        made = stores[0].create_shipment(shipment_row(ta), key("q"), max_open=3)
        assert stores[1].create_shipment(shipment_row(ta), key("q"), max_open=3) == made
        with pytest.raises(QuotaReached):
            stores[1].create_shipment(shipment_row(ta), key("q2"), max_open=3)
    finally:
        for s in stores:
            s.close()


def test_pages_are_newest_first_filtered_and_stable_under_inserts(store: Store, ta: str) -> None:
    t0 = now() - DAY
    rows = [
        shipment_row(ta, created_at=t0 + timedelta(seconds=n), reference="R1" if n % 2 else "R2", closed=n % 3 == 0)
        for n in range(9)
    ]
    for r in rows:
        store.create_shipment(r)
    store.create_shipment(shipment_row(ta + "-b", created_at=t0))
    newest_first = [r.id for r in reversed(rows)]
    seen: list[str] = []
    after = None
    while True:
        page = store.list_shipments(ShipmentPage(ta, limit=4, after=after))
        seen += [r.id for r in page]
        if len(page) < 4:
            break
        after = (page[-1].created_at, page[-1].id)
        store.create_shipment(shipment_row(ta))  # newer than every page: never shows up further down
    assert seen == newest_first
    r1 = store.list_shipments(ShipmentPage(ta, reference="R1", closed=False, limit=100))
    assert [r.id for r in r1] == [r.id for r in reversed(rows) if r.reference == "R1" and not r.closed]
    assert store.list_shipments(ShipmentPage("tenant-c")) == []


def test_purge_drops_old_closed_shipments_only(store: Store, ta: str) -> None:
    old = now() - 40 * DAY
    old_closed = shipment_row(ta, created_at=old, closed=True)
    old_open = shipment_row(ta, created_at=old)
    new_closed = shipment_row(ta, closed=True)
    old_but_busy = shipment_row(ta, created_at=old)  # closed after a placement yesterday
    for r in (old_open, new_closed, old_but_busy):
        store.create_shipment(r)
    store.create_shipment(old_closed, IdempotencyKey("gone", "fp", old))
    store.create_shipment(shipment_row(ta, created_at=old), IdempotencyKey("stale", "fp", old))
    store.append_placement(placement_row(old_but_busy.id, 1, created_at=now() - DAY))
    store.close_shipment(ta, old_but_busy.id)
    assert store.purge(now() - 30 * DAY, now() - DAY) == (1, 1)
    assert store.get_shipment(ta, old_closed.id) is None
    assert store.placements(old_closed.id) == []
    for kept in (old_open, new_closed, old_but_busy):
        assert store.get_shipment(ta, kept.id) is not None
    assert len(store.placements(old_but_busy.id)) == 1
    assert store.purge(now() - 30 * DAY, now() - DAY) == (0, 0)


def test_a_token_bucket_is_shared_by_store_instances(store_url: str, ta: str) -> None:
    stores = [open_store(store_url, pool_size=2) for _ in range(2)]
    try:
        granted = [stores[n % 2].take_tokens(ta, 1, rate=2.0, burst=3.0) for n in range(3)]
        assert granted == [0.0, 0.0, 0.0]
        wait = stores[1].take_tokens(ta, 1, rate=2.0, burst=3.0)
        assert 0.3 < wait <= 0.5
        assert stores[0].take_tokens(ta + "-b", 1, rate=2.0, burst=3.0) == 0.0  # per tenant
        time.sleep(wait + 0.05)
        assert stores[0].take_tokens(ta, 1, rate=2.0, burst=3.0) == 0.0
        # an order larger than the burst passes on a full bucket and leaves it in debt
        time.sleep(1.6)
        assert stores[0].take_tokens(ta, 10, rate=2.0, burst=3.0) == 0.0
        assert stores[1].take_tokens(ta, 1, rate=2.0, burst=3.0) > 3.0
    finally:
        for s in stores:
            s.close()


def test_listing_is_served_by_an_index(store: Store, store_url: str, ta: str) -> None:
    for n in range(20):
        store.create_shipment(shipment_row(ta, reference=f"R{n % 3}"))
    queries = {
        "shipments_tenant_created": "SELECT id FROM {q}shipments WHERE tenant = {m} ORDER BY created_at DESC, id DESC "
                                    "LIMIT 5",
        "shipments_tenant_reference": "SELECT id FROM {q}shipments WHERE tenant = {m} AND reference = {m} "
                                      "ORDER BY created_at DESC, id DESC LIMIT 5",
    }
    for index, sql in queries.items():
        if store_url.startswith("sqlite"):
            import sqlite3

            from service.store.sqlite import sqlite_path

            with sqlite3.connect(sqlite_path(store_url)) as conn:
                params = (ta, "R1")[: sql.count("{m}")]
                plan = " ".join(str(r) for r in conn.execute("EXPLAIN QUERY PLAN " + sql.format(q="", m="?"), params))
        else:
            import psycopg

            base, _, schema = store_url.partition("?schema=")
            with psycopg.connect(base, autocommit=True) as conn:
                # a 20-row table: make the planner show the index it would use on a large one
                conn.execute(f'ANALYZE "{schema}".shipments')
                for knob in ("seqscan", "bitmapscan", "sort"):
                    conn.execute(f"SET enable_{knob} = off")
                params = (ta, "R1")[: sql.count("{m}")]
                rows = conn.execute("EXPLAIN " + sql.format(q=f'"{schema}".', m="%s"), params).fetchall()
                plan = " ".join(str(r[0]) for r in rows)
        assert index in plan, plan
        assert "TEMP B-TREE" not in plan and "Sort" not in plan.split("Index")[0], plan  # no sort step


def test_a_page_carries_each_shipment_s_container_types(store: Store, ta: str) -> None:
    carton = ContainerSpec(40, 30, 30, name="carton", cost=1.0)
    crate = ContainerSpec(80, 60, 40, max_weight=200.0, name="crate", cost=2.5)
    pallet = ContainerSpec(120, 80, 150, name="pallet", cost=4.0)
    t0 = now() - DAY
    made = [
        shipment_row(ta, created_at=t0, container=ContainerSpec.frame((carton, crate)), types=(carton, crate)),
        shipment_row(ta, created_at=t0 + timedelta(seconds=1)),
        shipment_row(ta, created_at=t0 + timedelta(seconds=2), container=ContainerSpec.frame((pallet, carton, crate)),
                     types=(pallet, carton, crate), sequence=(2, 0)),
    ]
    for r in made:
        store.create_shipment(r)
    page = store.list_shipments(ShipmentPage(ta, limit=10))
    assert [r.id for r in page] == [r.id for r in reversed(made)]
    # the same rows as one read each gives, types in position order
    assert page == [store.get_shipment(ta, r.id) for r in reversed(made)]
    assert [[t.name for t in r.types] for r in page] == [["pallet", "carton", "crate"], [], ["carton", "crate"]]
