"""`python -m service` / `packing-service`: serve with uvicorn, settings from PACKING_* variables.

PACKING_WORKERS=1 (default) runs the app in this process; more starts uvicorn's supervisor with
that many worker processes, each building its app through `service.app:app_from_env`.
Unset, PACKING_VIEW_LINK_SECRET is drawn here once for all the workers, so each accepts the others' links.
Bad settings (e.g. a malformed PACKING_API_KEYS) print the reason and exit with status 2.

`python -m service purge` (cron-able): delete the closed shipments older than PACKING_RETENTION_DAYS
(created and last placed before then; open shipments never) and the expired idempotency keys, print
how many, exit 0; 1 if the store is unreachable, 2 for bad settings or PACKING_RETENTION_DAYS unset.
"""

from __future__ import annotations

import os
import secrets
import sys

from pydantic import ValidationError


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args and args[0] == "purge":
        return purge()
    if args and args[0] in ("-h", "--help"):
        print(__doc__)
        print("Settings (environment): PACKING_HOST, PACKING_PORT, PACKING_WORKERS, PACKING_DATABASE_URL,")
        print("PACKING_API_KEYS, PACKING_MODELS_DIR, PACKING_MAX_BODY_BYTES, PACKING_MAX_SIDE, PACKING_MAX_CELLS,")
        print("PACKING_MAX_CONTAINERS, PACKING_STATE_CACHE_MB, PACKING_DB_POOL_SIZE, PACKING_DB_POOL_TIMEOUT_S,")
        print("PACKING_RETENTION_DAYS, PACKING_PURGE_INTERVAL_S, PACKING_QUOTA_*, PACKING_VIEW_LINK_SECRET,")
        print("PACKING_VIEW_LINK_TTL_S, PACKING_LOG_LEVEL, ...")
        print("`python -m service purge`: one pass of the retention purge (see above).")
        return 0
    import uvicorn

    from service.settings import Settings, configure_logging

    try:
        settings = Settings()
    except ValidationError as exc:
        print(f"packing-service: bad settings:\n{exc}", file=sys.stderr)
        return 2
    configure_logging(settings.log_level)
    common = {
        "host": settings.host,
        "port": settings.port,
        "log_level": settings.log_level.lower(),
        "access_log": settings.access_log,
        "timeout_graceful_shutdown": 10,
    }
    if settings.workers > 1:
        if settings.view_link_secret is None:
            # every worker must accept the links any of them signs: they inherit one key drawn here
            os.environ["PACKING_VIEW_LINK_SECRET"] = secrets.token_hex(32)
        uvicorn.run("service.app:app_from_env", factory=True, workers=settings.workers, **common)  # type: ignore[arg-type]
    else:
        from service.app import create_app, freeze_after_full_collections

        freeze_after_full_collections()
        uvicorn.run(create_app(settings), **common)  # type: ignore[arg-type]
    return 0


def purge() -> int:
    """The `purge` command: one pass of the retention purge."""
    from service.settings import Settings, configure_logging

    try:
        settings = Settings()
    except ValidationError as exc:
        print(f"packing-service purge: bad settings:\n{exc}", file=sys.stderr)
        return 2
    configure_logging("warning")
    from service.app import purge_command

    return purge_command(settings)


if __name__ == "__main__":
    sys.exit(main())
