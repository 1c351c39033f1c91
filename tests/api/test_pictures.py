"""The pictures of a shipment over HTTP: render.svg, signed viewer links, the viewer page, offline /docs and /redoc."""

from __future__ import annotations

import json
import re
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

import pytest
from fastapi.testclient import TestClient

from service.api.link_signing import link_query
from service.render import box_colour
from tests.api.helpers import AUTH_A, AUTH_B, assert_problem, new_shipment

SVG = "{http://www.w3.org/2000/svg}"
# sizes that first fit puts into two 20x10x10 containers: boxes 1-4 in container 0, 5-6 in container 1
SMALL = {"length": 20, "width": 10, "height": 10}
BOXES = [(10, 10, 5), (10, 10, 5), (10, 10, 5), (10, 10, 5), (10, 10, 10), (5, 10, 10)]


@pytest.fixture
def app_client(tmp_path: Path, client_for: Callable[..., TestClient]) -> TestClient:
    return client_for(f"sqlite:///{tmp_path / 'pictures.db'}", view_link_secret="s" * 32)


def loaded(c: TestClient) -> tuple[str, list[dict[str, Any]]]:
    sid = new_shipment(c, container=SMALL, max_containers=3, policy="first_fit")["id"]
    for n, (length, width, height) in enumerate(BOXES, start=1):
        r = c.post(f"/v1/shipments/{sid}/placements", headers=AUTH_A,
                   json={"box_id": f"BOX-{n}", "size": {"length": length, "width": width, "height": height}})
        assert r.status_code == 201, r.text
    placements = c.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()["placements"]
    assert [p["container"] for p in placements] == [0, 0, 0, 0, 1, 1]
    return sid, placements


def box_seqs(svg: str) -> list[int]:
    root = ET.fromstring(svg)
    return [int(g.attrib["data-seq"]) for g in root.iter(f"{SVG}g") if g.get("class") == "box"]


def test_render_svg_draws_each_container_and_each_step(app_client: TestClient) -> None:
    c = app_client
    sid, _ = loaded(c)
    r = c.get(f"/v1/shipments/{sid}/containers/0/render.svg", headers=AUTH_A)
    assert r.status_code == 200 and r.headers["content-type"].startswith("image/svg+xml")
    assert box_seqs(r.text) == [1, 2, 3, 4]
    assert "container 0, 4 boxes, fill 100.0 %" in r.text
    assert box_seqs(c.get(f"/v1/shipments/{sid}/containers/1/render.svg", headers=AUTH_A).text) == [5, 6]
    assert box_seqs(c.get(f"/v1/shipments/{sid}/containers/0/render.svg?upto=2", headers=AUTH_A).text) == [1, 2]
    assert box_seqs(c.get(f"/v1/shipments/{sid}/containers/1/render.svg?upto=5", headers=AUTH_A).text) == [5]
    # container 1 is opened by placement 5: after placement 4 it is drawn empty
    empty = c.get(f"/v1/shipments/{sid}/containers/1/render.svg?upto=4", headers=AUTH_A)
    assert empty.status_code == 200 and box_seqs(empty.text) == []
    assert box_seqs(c.get(f"/v1/shipments/{sid}/containers/0/render.svg?upto=0", headers=AUTH_A).text) == []


def test_bad_container_or_upto_is_a_problem_and_changes_nothing(app_client: TestClient) -> None:
    c = app_client
    sid, _ = loaded(c)
    before = c.get(f"/v1/shipments/{sid}", headers=AUTH_A).json()
    base = f"/v1/shipments/{sid}/containers"
    assert "opened containers 0 to 1" in assert_problem(c.get(f"{base}/2/render.svg", headers=AUTH_A), 404,
                                                        "not-found")["detail"]
    assert "at most the 6 placements" in assert_problem(
        c.get(f"{base}/0/render.svg?upto=7", headers=AUTH_A), 422, "invalid-input")["detail"]
    assert_problem(c.get(f"{base}/0/render.svg?upto=-1", headers=AUTH_A), 422, "validation-error")
    assert_problem(c.get(f"{base}/0/render.svg?upto=two", headers=AUTH_A), 422, "validation-error")
    assert_problem(c.get(f"{base}/-1/render.svg", headers=AUTH_A), 422, "validation-error")
    assert_problem(c.get(f"{base}/first/render.svg", headers=AUTH_A), 422, "validation-error")
    assert_problem(c.get(f"{base}/0/render.svg", headers=AUTH_B), 404, "not-found")  # another tenant's
    assert_problem(c.get(f"{base}/0/render.svg"), 401, "unauthorized")
    assert_problem(c.get(f"/v1/shipments/{'0' * 32}/containers/0/render.svg", headers=AUTH_A), 404, "not-found")
    fresh = new_shipment(c)["id"]
    assert "no container yet" in assert_problem(
        c.get(f"/v1/shipments/{fresh}/containers/0/render.svg", headers=AUTH_A), 404)["detail"]
    assert c.get(f"/v1/shipments/{sid}", headers=AUTH_A).json() == before


def _link(c: TestClient, sid: str, headers: dict[str, str] = AUTH_A) -> str:
    r = c.post(f"/v1/shipments/{sid}/view-links", headers=headers)
    assert r.status_code == 201, r.text
    url: str = r.json()["url"]
    return url


def _page_data(html: str) -> dict[str, Any]:
    match = re.search(r'<script type="application/json" id="shipment">(.*?)</script>', html, re.S)
    assert match is not None, html[:500]
    data: dict[str, Any] = json.loads(match.group(1))
    return data


def test_a_view_link_opens_the_viewer_without_a_key(app_client: TestClient) -> None:
    c = app_client
    sid, placements = loaded(c)
    r = c.post(f"/v1/shipments/{sid}/view-links", headers=AUTH_A)
    assert r.status_code == 201
    body = r.json()
    url = urlsplit(body["url"])
    assert url.path == f"/v1/shipments/{sid}/view"
    query = {k: v[0] for k, v in parse_qs(url.query).items()}
    assert query["tenant"] == "tenant-a" and abs(int(query["expires"]) - (time.time() + 900)) < 30
    assert body["expires_at"].startswith(time.strftime("%Y-%m-%dT", time.gmtime(int(query["expires"]))))
    page = c.get(body["url"])  # no Authorization header
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert '"three": "/static/vendor/three/three.module.js"' in page.text and "/static/viewer.js" in page.text
    assert "http://" not in page.text.replace(body["url"], "") and "https://" not in page.text
    data = _page_data(page.text)
    assert [p["seq"] for p in data["placements"]] == [p["seq"] for p in placements]
    assert [p["colour"] for p in data["placements"]] == [box_colour(p["seq"]) for p in placements]
    assert [p["position"] for p in data["placements"]] == [list(p["position"].values()) for p in placements]
    assert data["containers_used"] == 2
    # the same link opens the container drawings the page links to, and nothing else
    svg = c.get(f"/v1/shipments/{sid}/containers/1/render.svg?{url.query}&upto=5")
    assert svg.status_code == 200 and box_seqs(svg.text) == [5]
    assert_problem(c.get(f"/v1/shipments/{sid}?{url.query}"), 401)
    assert_problem(c.post(f"/v1/shipments/{sid}/close?{url.query}"), 401)
    # a bearer key opens the page too
    assert c.get(f"/v1/shipments/{sid}/view", headers=AUTH_A).status_code == 200


def test_forged_expired_or_moved_links_are_refused(app_client: TestClient) -> None:
    c = app_client
    sid, _ = loaded(c)
    other = new_shipment(c)["id"]
    url = urlsplit(_link(c, sid))
    query = {k: v[0] for k, v in parse_qs(url.query).items()}
    page = f"/v1/shipments/{sid}/view"

    def refused(path: str, params: dict[str, str], why: str) -> None:
        body = assert_problem(c.get(path, params=params), 403, "link-refused")
        assert why in body["detail"], body

    refused(page, {**query, "signature": "0" * 64}, "signature does not match")
    refused(page, {**query, "tenant": "tenant-b"}, "signature does not match")
    refused(page, {**query, "expires": str(int(query["expires"]) + 3600)}, "signature does not match")
    refused(f"/v1/shipments/{other}/view", query, "signature does not match")  # another shipment's link
    refused(page, {k: v for k, v in query.items() if k != "signature"}, "lacks signature")
    refused(page, {**query, "expires": "soon"}, "not a unix time")
    key = c.app.state.settings.view_link_key  # type: ignore[attr-defined]
    expired = link_query(key, sid, "tenant-a", int(time.time()) - 1)
    refused(page, expired, "expired")
    refused(f"/v1/shipments/{sid}/containers/0/render.svg", expired, "expired")
    # signed with another key (another deployment's, or a guess)
    refused(page, link_query(b"k" * 32, sid, "tenant-a", int(time.time()) + 600), "signature does not match")
    assert_problem(c.get(page), 401, "unauthorized")


def test_view_links_answer_only_for_the_tenants_own_shipments(app_client: TestClient) -> None:
    c = app_client
    sid, _ = loaded(c)
    assert_problem(c.post(f"/v1/shipments/{sid}/view-links", headers=AUTH_B), 404, "not-found")
    assert_problem(c.post(f"/v1/shipments/{'a' * 32}/view-links", headers=AUTH_A), 404, "not-found")
    assert_problem(c.post(f"/v1/shipments/{sid}/view-links"), 401, "unauthorized")
    # tenant b's link to its own shipment does not open tenant a's
    theirs = new_shipment(c, headers=AUTH_B)["id"]
    query = urlsplit(_link(c, theirs, AUTH_B)).query
    assert_problem(c.get(f"/v1/shipments/{sid}/view?{query}"), 403, "link-refused")
    assert c.get(f"/v1/shipments/{theirs}/view?{query}").status_code == 200


def test_replicas_sharing_the_secret_accept_each_others_links(
    tmp_path: Path, client_for: Callable[..., TestClient]
) -> None:
    url = f"sqlite:///{tmp_path / 'shared.db'}"
    first = client_for(url, view_link_secret="shared-secret-of-the-fleet")
    second = client_for(url, view_link_secret="shared-secret-of-the-fleet")
    elsewhere = client_for(url, view_link_secret="some-other-secret-value")
    unset = client_for(url)
    sid = new_shipment(first)["id"]
    link = _link(first, sid)
    assert second.get(link).status_code == 200
    assert_problem(elsewhere.get(link), 403, "link-refused")
    assert_problem(unset.get(link), 403, "link-refused")  # unset: this process drew a key of its own
    assert unset.get(_link(unset, sid)).status_code == 200


def _local_assets(html: str) -> list[str]:
    urls = re.findall(r'(?:src|href)="([^"]+)"', html) + re.findall(r"url: '([^']+)'", html)
    assert urls
    assert all(u.startswith("/") for u in urls), urls  # nothing from another host
    return urls


def test_docs_and_redoc_use_only_the_services_own_assets(app_client: TestClient) -> None:
    c = app_client
    for page, needed in (("/docs", "swagger-ui-bundle.js"), ("/redoc", "redoc.standalone.js")):
        r = c.get(page)
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
        assert "cdn" not in r.text.lower() and "googleapis" not in r.text
        urls = _local_assets(r.text)
        assert any(u.endswith(needed) for u in urls)
        for u in urls:
            asset = c.get(u)
            assert asset.status_code == 200, u
            assert len(asset.content) > 100, u
    assert c.get("/docs/oauth2-redirect").status_code == 200
    assert "SwaggerUIBundle" in c.get("/static/vendor/swagger-ui/swagger-ui-bundle.js").text
    assert "export" in c.get("/static/vendor/three/three.module.js").text
    assert "OrbitControls" in c.get("/static/vendor/three/addons/controls/OrbitControls.js").text
    assert_problem(c.get("/static/vendor/nothing.js"), 404)


def test_a_reference_cannot_break_out_of_the_page(app_client: TestClient) -> None:
    c = app_client
    reference = "</script><script>alert(1)</script> {{shipment}} & <b>"
    sid = new_shipment(c, reference=reference)["id"]
    page = c.get(_link(c, sid)).text
    assert "<script>alert(1)" not in page and "<b>" not in page
    assert "&lt;/script&gt;&lt;script&gt;alert(1)&lt;/script&gt; {{shipment}} &amp; &lt;b&gt;" in page  # the title
    assert _page_data(page)["reference"] == reference
    assert page.count('<script type="application/json" id="shipment">') == 1
