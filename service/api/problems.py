"""RFC 9457 problem details: every error the service returns is `application/problem+json`.

Body: {"type", "title", "status", "detail"} and, for validation errors, "errors": a list of
{"loc", "msg", "type"} (the pydantic error, without the offending input echoed back).
Type URIs are `PROBLEM_BASE + slug`; the slugs are the `ProblemType` members below. `instance`
is left out: shipment ids already appear in the request path the client knows.

The application layer's refusals (service.packing.errors) map to their types in DOMAIN_PROBLEMS, one
entry per error class; the detail is the error's message.

Mapping of the framework's own errors (decided here):
- JSON that does not parse, an empty body where one is required, or a body that cannot be
  decoded -> 400 malformed-json; a well-formed body with wrong values -> 422 validation-error.
- Starlette/FastAPI HTTP errors keep their status (404 unknown route, 405 wrong method with
  an Allow header naming every method served on the path, ...) and get the matching problem type.
- Anything unexpected -> 500 internal-error with a generic detail (the traceback goes to the
  log, never to the client). No input is known to reach it; tests assert it never happens.
"""

from __future__ import annotations

import enum
import logging
import re
from collections.abc import Mapping, Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import JSONResponse, Response

from service.packing import errors as domain

log = logging.getLogger("service.problems")

PROBLEM_BASE = "https://packing.example/problems/"
MEDIA_TYPE = "application/problem+json"


class ProblemType(enum.Enum):
    """(status, title) of each problem type; the member value's slug ends the type URI."""

    MALFORMED_JSON = (400, "Malformed JSON body", "malformed-json")
    BAD_REQUEST = (400, "Bad request", "bad-request")
    UNAUTHORIZED = (401, "Missing or wrong API key", "unauthorized")
    LINK_REFUSED = (403, "Viewer link refused", "link-refused")
    NOT_FOUND = (404, "Not found", "not-found")
    METHOD_NOT_ALLOWED = (405, "Method not allowed", "method-not-allowed")
    SHIPMENT_CLOSED = (409, "Shipment is closed", "shipment-closed")
    BOX_ID_CONFLICT = (409, "box_id already used with another box", "box-id-conflict")
    OPEN_SHIPMENTS_QUOTA = (409, "Open shipments quota reached", "open-shipments-quota")
    PAYLOAD_TOO_LARGE = (413, "Request body too large", "payload-too-large")
    UNSUPPORTED_MEDIA_TYPE = (415, "Unsupported media type", "unsupported-media-type")
    VALIDATION_ERROR = (422, "Invalid request", "validation-error")
    INVALID_INPUT = (422, "Invalid values", "invalid-input")
    MODEL_UNAVAILABLE = (422, "Model unavailable", "model-unavailable")
    NO_FEASIBLE_POSITION = (422, "No feasible position", "no-feasible-position")
    IDEMPOTENCY_KEY_REUSED = (422, "Idempotency-Key already used for a different payload", "idempotency-key-reused")
    ORDER_QUOTA = (422, "Order over the boxes-per-order quota", "order-quota")
    RATE_LIMITED = (429, "Too many placements", "rate-limited")
    NOT_READY = (503, "Not ready", "not-ready")
    STORE_UNAVAILABLE = (503, "State store unavailable", "store-unavailable")
    BUSY = (503, "Shipment busy", "busy")
    INTERNAL = (500, "Internal error", "internal-error")

    @property
    def status(self) -> int:
        return int(self.value[0])

    @property
    def title(self) -> str:
        return str(self.value[1])

    @property
    def uri(self) -> str:
        return PROBLEM_BASE + str(self.value[2])


_BY_STATUS = {
    400: ProblemType.BAD_REQUEST,
    401: ProblemType.UNAUTHORIZED,
    404: ProblemType.NOT_FOUND,
    405: ProblemType.METHOD_NOT_ALLOWED,
    413: ProblemType.PAYLOAD_TOO_LARGE,
    415: ProblemType.UNSUPPORTED_MEDIA_TYPE,
    422: ProblemType.VALIDATION_ERROR,
}


RETRY_AFTER = {"Retry-After": "1"}

DOMAIN_PROBLEMS: dict[type[domain.PackingError], tuple[ProblemType, Mapping[str, str]]] = {
    domain.ShipmentNotFound: (ProblemType.NOT_FOUND, {}),
    domain.ShipmentIsClosed: (ProblemType.SHIPMENT_CLOSED, {}),
    domain.BoxIdReused: (ProblemType.BOX_ID_CONFLICT, {}),
    domain.NoFeasiblePosition: (ProblemType.NO_FEASIBLE_POSITION, {}),
    domain.InvalidRequest: (ProblemType.INVALID_INPUT, {}),
    domain.BoxTooLarge: (ProblemType.INVALID_INPUT, {}),
    domain.ModelNotServable: (ProblemType.MODEL_UNAVAILABLE, {}),
    domain.StoreUnavailable: (ProblemType.STORE_UNAVAILABLE, RETRY_AFTER),
    domain.ShipmentBusy: (ProblemType.BUSY, RETRY_AFTER),
    domain.IdempotencyKeyReused: (ProblemType.IDEMPOTENCY_KEY_REUSED, {}),
    domain.OpenShipmentsQuota: (ProblemType.OPEN_SHIPMENTS_QUOTA, {}),
    domain.OrderQuota: (ProblemType.ORDER_QUOTA, {}),
    domain.RateLimited: (ProblemType.RATE_LIMITED, {}),  # Retry-After: the error's own (_domain_handler)
}
"""Each refusal of the application layer (service.packing) -> its problem type and response headers."""


class Problem(Exception):
    """Raised anywhere in the HTTP layer; rendered as problem+json by the handler below."""

    def __init__(
        self,
        kind: ProblemType,
        detail: str,
        headers: Mapping[str, str] | None = None,
        extra: Mapping[str, Any] | None = None,
    ):
        super().__init__(detail)
        self.kind = kind
        self.detail = detail
        self.headers = dict(headers or {})
        self.extra = dict(extra or {})

    def response(self) -> JSONResponse:
        return problem_response(self.kind, self.detail, self.headers, self.extra)


def problem_body(kind: ProblemType, detail: str, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    body: dict[str, Any] = {"type": kind.uri, "title": kind.title, "status": kind.status, "detail": detail}
    if extra:
        body.update(extra)
    return body


def problem_response(
    kind: ProblemType,
    detail: str,
    headers: Mapping[str, str] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> JSONResponse:
    return JSONResponse(
        problem_body(kind, detail, extra), status_code=kind.status, headers=dict(headers or {}), media_type=MEDIA_TYPE
    )


def _error_list(errors: Sequence[Any]) -> list[dict[str, Any]]:
    # The pydantic error minus "input" and "ctx": echoing input back can be large and may hold
    # values (bytes, exceptions) that are not JSON.
    out = []
    for e in errors:
        loc = [part if isinstance(part, (int, str)) else str(part) for part in e.get("loc", ())]
        out.append({"loc": loc, "msg": str(e.get("msg", "")), "type": str(e.get("type", ""))})
    return out


def _describe(errors: list[dict[str, Any]]) -> str:
    parts = []
    for e in errors[:5]:
        where = ".".join(str(p) for p in e["loc"][1:]) if e["loc"][:1] == ["body"] else ".".join(map(str, e["loc"]))
        parts.append(f"{where or 'body'}: {e['msg']}")
    more = f" (and {len(errors) - 5} more)" if len(errors) > 5 else ""
    return "; ".join(parts) + more


async def _validation_handler(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, RequestValidationError)
    raw = list(exc.errors())
    for e in raw:
        if e.get("type") == "json_invalid":
            reason = (e.get("ctx") or {}).get("error", "JSON decode error")
            position = e.get("loc", ("body", "?"))[-1]
            detail = f"request body is not valid JSON: {reason} at {position}"
            return problem_response(ProblemType.MALFORMED_JSON, detail)
        if e.get("type") == "missing" and tuple(e.get("loc", ())) == ("body",):
            return problem_response(ProblemType.MALFORMED_JSON, "request body is empty: a JSON object is required")
    errors = _error_list(raw)
    return problem_response(ProblemType.VALIDATION_ERROR, _describe(errors), extra={"errors": errors})


async def _http_handler(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, StarletteHTTPException)
    kind = _BY_STATUS.get(exc.status_code)
    headers = dict(exc.headers or {})
    detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
    if kind is None:
        # A status we do not name: keep it, with a generic type.
        body = {"type": "about:blank", "title": detail, "status": exc.status_code, "detail": detail}
        return JSONResponse(body, status_code=exc.status_code, headers=headers, media_type=MEDIA_TYPE)
    if exc.status_code == 400:
        kind = ProblemType.MALFORMED_JSON
        detail = f"request body could not be parsed: {detail}"
    elif exc.status_code == 404:
        detail = f"no route {request.url.path}" if detail == "Not Found" else detail
    elif exc.status_code == 405:
        detail = f"method {request.method} is not allowed on {request.url.path}"
        headers["Allow"] = _allowed(request, headers.get("Allow", ""))
    return problem_response(kind, detail, headers)


_METHOD_ORDER = ("get", "head", "post", "put", "patch", "delete")


def _allowed(request: Request, named: str) -> str:
    """Every method the API serves on this path, from its OpenAPI paths (the router's 405 names only
    the first route's methods); `named` (the router's) for a path the schema does not list."""
    methods: set[str] = set()
    for template, operations in request.app.openapi().get("paths", {}).items():
        pattern = re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(template))
        if re.fullmatch(pattern, request.url.path):
            methods |= {m for m in operations if m in _METHOD_ORDER}
    if not methods:
        return named
    return ", ".join(m.upper() for m in sorted(methods, key=_METHOD_ORDER.index))


def refusal_response(exc: Exception, method: str, path: str) -> Response:
    """The problem+json answer to an error a route raised: a Problem, a refusal of the application
    layer, else 500 (logged). Shared by the exception handlers and the placement fast path."""
    if isinstance(exc, Problem):
        return exc.response()
    if isinstance(exc, domain.PackingError) and type(exc) in DOMAIN_PROBLEMS:
        kind, headers = DOMAIN_PROBLEMS[type(exc)]
        if isinstance(exc, domain.RateLimited):
            headers = {**headers, "Retry-After": str(exc.retry_after_s)}
        return problem_response(kind, str(exc), headers)
    log.exception("unhandled error on %s %s", method, path, exc_info=exc)
    return problem_response(ProblemType.INTERNAL, "internal error; see the service log")


async def _refusal_handler(request: Request, exc: Exception) -> Response:
    return refusal_response(exc, request.method, request.url.path)


def install_handlers(app: FastAPI) -> None:
    """Route every error the app can raise through problem+json."""
    app.add_exception_handler(RequestValidationError, _validation_handler)
    app.add_exception_handler(StarletteHTTPException, _http_handler)
    app.add_exception_handler(Problem, _refusal_handler)
    app.add_exception_handler(domain.PackingError, _refusal_handler)
    app.add_exception_handler(Exception, _refusal_handler)
