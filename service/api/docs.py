"""/docs and /redoc, from the service's own copies of Swagger UI and ReDoc: they work with no internet.

FastAPI's built-in pages load their scripts from a CDN; the app turns them off (docs_url=None,
redoc_url=None) and this router serves the same pages pointing at /static/vendor/ instead. Google
Fonts, which ReDoc's page would fetch, are left out: the page falls back to the browser's fonts.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from starlette.responses import HTMLResponse

from .assets import vendor_url

router = APIRouter(include_in_schema=False)
OAUTH2_REDIRECT = "/docs/oauth2-redirect"


@router.get("/docs")
async def swagger_ui(request: Request) -> HTMLResponse:
    return get_swagger_ui_html(
        openapi_url=request.app.openapi_url,
        title=f"{request.app.title} - Swagger UI",
        oauth2_redirect_url=OAUTH2_REDIRECT,
        swagger_js_url=vendor_url("swagger-ui/swagger-ui-bundle.js"),
        swagger_css_url=vendor_url("swagger-ui/swagger-ui.css"),
        swagger_favicon_url=vendor_url("swagger-ui/favicon-32x32.png"),
    )


@router.get(OAUTH2_REDIRECT)
async def swagger_ui_redirect() -> HTMLResponse:
    return get_swagger_ui_oauth2_redirect_html()


@router.get("/redoc")
async def redoc(request: Request) -> HTMLResponse:
    return get_redoc_html(
        openapi_url=request.app.openapi_url,
        title=f"{request.app.title} - ReDoc",
        redoc_js_url=vendor_url("redoc/redoc.standalone.js"),
        redoc_favicon_url=vendor_url("swagger-ui/favicon-32x32.png"),
        with_google_fonts=False,
    )
