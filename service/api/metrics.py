"""Prometheus metrics, one registry per app (so several apps in one test process do not clash).

- packing_http_request_duration_seconds{method, route, status}: histogram of request latency as
  seen by the ASGI app (route = the matched path template, "unmatched" for unknown paths, so ids
  never become label values).
- packing_placements_total{policy}: placements acknowledged (201).
- packing_rejections_total{policy, reason}: boxes refused after validation, by reason
  ("no-feasible-position", "box-too-large").
- packing_lost_races_total: optimistic appends that lost to another writer (another worker or replica
  appended to the same shipment first), each followed by a catch-up and a new decision.
- packing_serialised_decisions_total: placements and picks that, after three lost races, decided with
  the store's write lock held (a sign of several writers on one shipment).
- packing_live_shipments / packing_live_state_bytes: the heightmap cache (gauges, read at scrape).

With PACKING_WORKERS > 1 each worker process has its own registry and a scrape reaches one of
them; multi-process aggregation (prometheus_client's multiprocess mode) is not set up.
"""

from __future__ import annotations

from collections.abc import Callable

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest

LATENCY_BUCKETS = (0.0005, 0.001, 0.002, 0.003, 0.005, 0.0075, 0.01, 0.02, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 10.0)
"""Seconds; dense around the 2 ms p50 / 10 ms p99 targets."""


class Metrics:
    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.latency = Histogram(
            "packing_http_request_duration_seconds",
            "HTTP request latency inside the app, seconds",
            ("method", "route", "status"),
            buckets=LATENCY_BUCKETS,
            registry=self.registry,
        )
        self.placements = Counter(
            "packing_placements", "Placements acknowledged, by policy", ("policy",), registry=self.registry
        )
        self.rejections = Counter(
            "packing_rejections", "Boxes refused after validation, by policy and reason", ("policy", "reason"),
            registry=self.registry,
        )
        self.lost_races = Counter(
            "packing_lost_races", "Optimistic appends that lost to another writer", registry=self.registry
        )
        self.serialised_decisions = Counter(
            "packing_serialised_decisions",
            "Placements and picks decided with the store's write lock held after lost races",
            registry=self.registry,
        )
        self.live_shipments = Gauge(
            "packing_live_shipments", "Shipments whose state is cached in this process", registry=self.registry
        )
        self.live_bytes = Gauge(
            "packing_live_state_bytes", "Bytes of cached heightmaps in this process", registry=self.registry
        )

    # -- service.packing.PackingEvents --

    def placed(self, policy: str) -> None:
        self.placements.labels(policy=policy).inc()

    def rejected(self, policy: str, reason: str) -> None:
        self.rejections.labels(policy=policy, reason=reason).inc()

    def lost_race(self) -> None:
        self.lost_races.inc()

    def serialised(self) -> None:
        self.serialised_decisions.inc()

    def bind_cache(self, info: Callable[[], tuple[int, int]]) -> None:
        self.live_shipments.set_function(lambda: float(info()[0]))
        self.live_bytes.set_function(lambda: float(info()[1]))

    def render(self) -> bytes:
        return generate_latest(self.registry)
