"""The outermost ASGI middleware: latency metrics, body size, authentication, content type.

It runs before routing and body parsing, so the answers come in this order, whatever the body:
413 (Content-Length over the limit) -> 401 (routes under /v1 without a valid key) -> 415 (a body
that is not JSON) -> then the app: 400 malformed JSON, 422 invalid values, 404, 409, ...

Decisions where the issue is silent:
- The size limit is enforced twice: a declared Content-Length above it is refused before reading,
  and the bytes actually streamed are counted (chunked bodies, lying Content-Length), refused with
  413 as soon as they pass the limit.
- Authentication covers every route under /v1 (policies included); /livez, /readyz, /metrics,
  /docs, /redoc, /openapi.json and /static (browser assets, no tenant data) are open (probes and
  scrapers carry no tenant key). The key is compared
  with hmac.compare_digest against each configured key.
- A GET of the viewer page or of a container drawing without an Authorization header may instead carry a
  signed link's query (tenant, expires, signature; see link_signing): a valid one authenticates as its
  tenant, a forged or expired one is refused with 403 link-refused. A bearer key, when sent, decides.
- A request under /v1 that carries a body must say `application/json` (or `application/*+json`);
  a body-less request (POST .../close, DELETE) needs no content type.
"""

from __future__ import annotations

import hmac
import re
import time
from typing import Any
from urllib.parse import parse_qsl

from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.settings import OPEN_TENANT, Settings

from .link_signing import LINK_FIELDS, SIGNED_PATHS, LinkRefused, verified_tenant
from .metrics import Metrics
from .problems import ProblemType, problem_response

TENANT_KEY = "packing.tenant"
"""Scope key holding the authenticated tenant."""
_ORDERS = re.compile(r"/v1/shipments/[^/]+/orders")


class BodyTooLarge(StarletteHTTPException):
    """Raised from `receive` once the streamed body passes the limit. An HTTPException, so that
    FastAPI's body reader re-raises it (it turns other errors into 400) and the problem handler
    renders it as 413."""

    def __init__(self, limit: int):
        super().__init__(413, f"request body is larger than {limit} bytes")
        self.limit = limit


class Guard:
    def __init__(self, app: ASGIApp, settings: Settings, metrics: Metrics):
        self.app = app
        self.limit = settings.max_body_bytes
        self.order_limit = settings.max_order_body_bytes
        self.keys = list(settings.tenants_by_key.items())
        self.link_key = settings.view_link_key
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        status = [500, False]  # status code, response started

        async def send_tracking(message: Message) -> None:
            if message["type"] == "http.response.start":
                status[0] = message["status"]
                status[1] = True
            await send(message)

        try:
            limit = self._limit_for(scope)
            refusal = self._refusal(scope, limit)
            if refusal is not None:
                await refusal(scope, receive, send_tracking)
            else:
                await self.app(scope, self._limited(receive, limit), send_tracking)
        except BodyTooLarge as exc:
            if status[1]:
                raise
            await self._too_large(exc.limit)(scope, receive, send_tracking)
        finally:
            route = scope.get("route")
            template = getattr(route, "path", None) or "unmatched"
            self.metrics.latency.labels(scope["method"], template, str(status[0])).observe(
                time.perf_counter() - started
            )

    def _limit_for(self, scope: Scope) -> int:
        """POST /v1/shipments/{id}/orders carries up to 5000 boxes: its own limit; every other route: max_body_bytes."""
        if scope.get("method") == "POST" and _ORDERS.fullmatch(scope["path"]):
            return self.order_limit
        return self.limit

    def _refusal(self, scope: Scope, limit: int) -> Any:
        headers = _headers(scope)
        declared = headers.get("content-length")
        if declared is not None:
            if not declared.isdigit():
                return problem_response(ProblemType.BAD_REQUEST, "Content-Length must be a non-negative integer")
            if int(declared) > limit:
                return self._too_large(limit)
        path: str = scope["path"]
        if path == "/v1" or path.startswith("/v1/"):
            if "authorization" not in headers and scope.get("method") in ("GET", "HEAD"):
                signed = SIGNED_PATHS.fullmatch(path)
                query = dict(parse_qsl(scope.get("query_string", b"").decode("latin-1"))) if signed else {}
                if signed is not None and any(name in query for name in LINK_FIELDS):
                    try:
                        scope[TENANT_KEY] = verified_tenant(self.link_key, signed["shipment"], query, time.time())
                    except LinkRefused as exc:
                        return problem_response(ProblemType.LINK_REFUSED, str(exc))
                    return None
            tenant = self._tenant(headers.get("authorization"))
            if tenant is None:
                why = "the API key is not valid" if "authorization" in headers else "send Authorization: Bearer <key>"
                return problem_response(
                    ProblemType.UNAUTHORIZED,
                    why,
                    headers={"WWW-Authenticate": 'Bearer realm="packing"'},
                )
            scope[TENANT_KEY] = tenant
            has_body = (declared is not None and declared != "0") or "transfer-encoding" in headers
            if has_body and not _is_json(headers.get("content-type")):
                return problem_response(
                    ProblemType.UNSUPPORTED_MEDIA_TYPE,
                    f"request body must be application/json, not {headers.get('content-type') or 'untyped'}",
                )
        return None

    def _tenant(self, authorization: str | None) -> str | None:
        if not self.keys:
            return OPEN_TENANT
        if authorization is None:
            return None
        scheme, _, token = authorization.partition(" ")
        if scheme.lower() != "bearer" or not token.strip():
            return None
        offered = token.strip().encode()
        found = None
        for key, tenant in self.keys:  # no early exit: the time taken does not depend on which key matched
            if hmac.compare_digest(offered, key.encode()):
                found = tenant
        return found

    def _limited(self, receive: Receive, limit: int) -> Receive:
        seen = 0

        async def receive_limited() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise BodyTooLarge(limit)
            return message

        return receive_limited

    def _too_large(self, limit: int) -> Any:
        return problem_response(ProblemType.PAYLOAD_TOO_LARGE, f"request body is larger than {limit} bytes")


def _headers(scope: Scope) -> dict[str, str]:
    # latin-1 is how HTTP header bytes map to str; it never fails
    return {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", ())}


def _is_json(content_type: str | None) -> bool:
    if not content_type:
        return False
    media = content_type.split(";", 1)[0].strip().lower()
    main, _, sub = media.partition("/")
    return main == "application" and (sub == "json" or sub.endswith("+json"))
