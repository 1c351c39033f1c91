"""Signed viewer links: a browser that opens a link cannot send a bearer header, so the link carries its proof.

A link names the tenant and an expiry (unix seconds) beside the shipment in its path, and `signature`, the
hex HMAC-SHA256 under PACKING_VIEW_LINK_SECRET of the JSON array [shipment_id, tenant, expires] (JSON, so
that no tenant name can shift the boundary between the fields). It opens only the read-only pictures of
that one shipment (SIGNED_PATHS), until it expires; the Guard checks it where a bearer key is missing.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import re
from collections.abc import Mapping

SIGNED_PATHS = re.compile(r"/v1/shipments/(?P<shipment>[0-9a-f]{32})/(?:view|containers/[0-9]+/render\.svg)")
"""The GET routes a signed link opens: the viewer page and the container drawings it links to."""
LINK_FIELDS = ("tenant", "expires", "signature")


class LinkRefused(Exception):
    """A link whose signature does not match, whose expiry has passed, or that lacks a field."""


def signature(key: bytes, shipment_id: str, tenant: str, expires: int) -> str:
    message = json.dumps([shipment_id, tenant, expires], separators=(",", ":")).encode()
    return hmac.new(key, message, hashlib.sha256).hexdigest()


def link_query(key: bytes, shipment_id: str, tenant: str, expires: int) -> dict[str, str]:
    """The query parameters that make a link to `shipment_id` valid for `tenant` until `expires`."""
    return {"tenant": tenant, "expires": str(expires), "signature": signature(key, shipment_id, tenant, expires)}


def verified_tenant(key: bytes, shipment_id: str, query: Mapping[str, str], now: float) -> str:
    """The tenant a link's query proves, or LinkRefused saying why not."""
    missing = [name for name in LINK_FIELDS if not query.get(name)]
    if missing:
        raise LinkRefused(f"the link lacks {', '.join(missing)}")
    tenant, expires_text, offered = query["tenant"], query["expires"], query["signature"]
    if not expires_text.isdigit() or len(expires_text) > 12:
        raise LinkRefused("the link's expiry is not a unix time")
    expires = int(expires_text)
    expected = signature(key, shipment_id, tenant, expires)
    if not hmac.compare_digest(offered.encode(), expected.encode()):
        raise LinkRefused("the link's signature does not match")
    if expires <= now:
        raise LinkRefused("the link has expired: ask POST /v1/shipments/{id}/view-links for a new one")
    return tenant
