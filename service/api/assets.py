"""Where the files the service hands to browsers live: service/static/, served under /static/.

viewer.js and viewer.css are ours and committed; vendor/ is filled from npm by service/static/vendor.sh
(three.js, Swagger UI, ReDoc; versions and sha512 in service/static/vendor.lock) and is not committed.
"""

from __future__ import annotations

from pathlib import Path

STATIC_DIR = Path(__file__).resolve().parents[1] / "static"
STATIC_URL = "/static"
VENDOR_FILES = (
    "three/three.module.js",
    "three/three.core.js",
    "three/addons/controls/OrbitControls.js",
    "swagger-ui/swagger-ui-bundle.js",
    "swagger-ui/swagger-ui.css",
    "swagger-ui/favicon-32x32.png",
    "redoc/redoc.standalone.js",
)
"""The vendored files the pages here load; the app warns at start when one is missing."""


def vendor_url(path: str) -> str:
    return f"{STATIC_URL}/vendor/{path}"


def missing_vendor_files() -> list[str]:
    return [path for path in VENDOR_FILES if not (STATIC_DIR / "vendor" / path).is_file()]
