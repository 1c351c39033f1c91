"""A schemathesis check of our own (loaded through SCHEMATHESIS_HOOKS by test_schemathesis.py).

positive_data_acceptance is told to expect 422 too: a schema-valid request may still break a rule
the schema cannot state (a box larger than its container, no feasible position, a model named for a
policy other than packman), and the API answers those 422 invalid-input / no-feasible-position. This
check keeps the point of positive_data_acceptance: a schema-valid request is never refused as
*malformed* (400 malformed-json, 422 validation-error), except for the one cross-item rule JSON
Schema cannot express (a box_id listed twice in one request).
"""

from __future__ import annotations

from typing import Any

import schemathesis

_MALFORMED = ("/validation-error", "/malformed-json")


@schemathesis.check
def schema_valid_is_never_malformed(ctx: Any, response: Any, case: Any) -> bool | None:
    meta = case.meta
    if meta is None or not meta.generation.mode.is_positive or response.status_code not in (400, 422):
        return None
    try:
        body = response.json()
    except ValueError:
        return None
    if not isinstance(body, dict) or not str(body.get("type", "")).endswith(_MALFORMED):
        return None
    errors = body.get("errors") or []
    if errors and all("is listed twice" in str(e.get("msg", "")) for e in errors):
        return None
    raise AssertionError(f"a schema-valid request was refused as malformed: {body.get('detail')}")
