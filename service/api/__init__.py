"""The HTTP layer: a thin adapter over the application layer (service.packing).

Modules: schemas (bodies, validated here once), limits (the configurable size limits), guard (size,
auth, content type, latency), problems (RFC 9457 bodies, and the table mapping the application
layer's refusals to problem types), deps (shared dependencies and views), shipments, placements,
policies, health (probes and /metrics), metrics (the Prometheus registry; it counts the Packer's events).
"""
