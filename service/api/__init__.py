"""The HTTP layer (issue 3): one router per resource, the Guard middleware, the Packer.

Modules: schemas (bodies), guard (size, auth, content type, latency), packer (live states,
decisions, appends), deps (shared dependencies and views), shipments, placements, policies,
health (probes and /metrics), metrics (the Prometheus registry).
"""
