"""The viewer in a real browser: Debian's chromium, headless, against a real server process.

The shipment has known placements (first fit, 12 boxes over two containers). The page must report as many
box meshes in its scene as placements, step to #step=N with N meshes, draw something (the screenshot's
canvas is not one flat colour, and two steps look different), and refuse expired and forged links.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlencode, urlsplit

import httpx
import numpy as np
import pytest

from service.api.link_signing import link_query
from tests.api.helpers import AUTH_A, Server, launch
from tests.browser.chromium import DevTools, chromium_or_skip, dump_dom, element, screenshot

SECRET = "browser-test-view-link-secret"
BOXES = [(20, 15, 10)] * 6 + [(40, 30, 20)] * 6  # first fit: two containers of 80x45x45


@dataclass
class Loaded:
    server: Server
    shipment: str
    placements: list[dict[str, Any]]
    link: str


@pytest.fixture(scope="module")
def chromium() -> str:
    return chromium_or_skip()


@pytest.fixture(scope="module")
def loaded(tmp_path_factory: pytest.TempPathFactory, chromium: str) -> Iterator[Loaded]:
    tmp = tmp_path_factory.mktemp("viewer")
    server = launch(f"sqlite:///{tmp / 'viewer.db'}", tmp / "server.log", PACKING_VIEW_LINK_SECRET=SECRET)
    try:
        with httpx.Client(base_url=server.base, headers=AUTH_A, timeout=30) as c:
            sid = c.post("/v1/shipments", json={"container": {"length": 80, "width": 45, "height": 45},
                                                "max_containers": 4, "policy": "first_fit"}).json()["id"]
            for n, (length, width, height) in enumerate(BOXES, start=1):
                r = c.post(f"/v1/shipments/{sid}/placements",
                           json={"box_id": f"CRATE-{n}", "size": {"length": length, "width": width, "height": height}})
                assert r.status_code == 201, r.text
            placements = c.get(f"/v1/shipments/{sid}").json()["placements"]
            link = c.post(f"/v1/shipments/{sid}/view-links").json()["url"]
        assert {p["container"] for p in placements} == {0, 1}
        yield Loaded(server, sid, placements, link)
    finally:
        server.stop()


def report(dom: str) -> dict[str, str]:
    found = element(dom, "current")
    assert found is not None, dom[-2000:]
    attributes, text = found
    assert "data-error" not in attributes, attributes
    return {**attributes, "text": text}


def test_the_page_draws_one_mesh_per_placement(loaded: Loaded, chromium: str, tmp_path: Path) -> None:
    started = time.perf_counter()
    shown = report(dump_dom(chromium, tmp_path / "profile", loaded.link))
    elapsed = time.perf_counter() - started
    assert shown["data-ready"] == "1"
    assert int(shown["data-boxes"]) == len(loaded.placements) == int(shown["data-total"])
    last = loaded.placements[-1]
    assert f"#{last['seq']} {last['box_id']}" in shown["text"]
    assert f"orientation {last['orientation']}" in shown["text"]
    assert elapsed < 60


@pytest.mark.parametrize(("step", "expected"), [(1, 1), (5, 5), (9, 9), (0, 0), (999, len(BOXES))])
def test_stepping_to_n_shows_n_boxes(loaded: Loaded, chromium: str, tmp_path: Path, step: int, expected: int) -> None:
    shown = report(dump_dom(chromium, tmp_path / "profile", f"{loaded.link}#step={step}"))
    assert int(shown["data-boxes"]) == expected and int(shown["data-step"]) == expected
    if expected:
        p = loaded.placements[expected - 1]
        x, y, z = p["position"].values()
        assert f"#{expected} {p['box_id']}: container {p['container']}, position ({x}, {y}, {z})" in shown["text"]
    else:
        assert "no box loaded yet" in shown["text"]


def _canvas(image: np.ndarray) -> np.ndarray:
    """The lower part of the screenshot, below the page's header: where the WebGL canvas is."""
    return image[image.shape[0] // 3:, :, :3].astype(np.float64)


def test_the_screenshot_shows_the_boxes(loaded: Loaded, chromium: str, tmp_path: Path) -> None:
    full = _canvas(screenshot(chromium, tmp_path / "p1", f"{loaded.link}#step={len(BOXES)}", tmp_path / "full.png"))
    one = _canvas(screenshot(chromium, tmp_path / "p2", f"{loaded.link}#step=1", tmp_path / "one.png"))
    assert full.var() > 200, full.var()  # flat background alone is ~0; coloured boxes make it vary
    assert full.var() > one.var()
    assert np.abs(full - one).mean() > 2  # the eleven later boxes really appear on screen


def test_expired_and_forged_links_are_refused(loaded: Loaded, chromium: str, tmp_path: Path) -> None:
    url = urlsplit(loaded.link)
    query = {k: v[0] for k, v in parse_qs(url.query).items()}
    base = f"{url.scheme}://{url.netloc}{url.path}"
    expired = link_query(SECRET.encode(), loaded.shipment, "tenant-a", int(time.time()) - 5)
    forged = {**query, "signature": query["signature"][::-1]}
    other_key = link_query(b"not-the-service-secret", loaded.shipment, "tenant-a", int(time.time()) + 600)
    for name, params, why in (("expired", expired, "expired"), ("forged", forged, "signature does not match"),
                              ("other key", other_key, "signature does not match")):
        dom = dump_dom(chromium, tmp_path / name, f"{base}?{urlencode(params)}", budget_ms=3000)
        assert element(dom, "current") is None, name
        assert "link-refused" in dom and why in dom, (name, dom[-1000:])
    with httpx.Client(timeout=10) as c:
        assert c.get(f"{base}?{urlencode(expired)}").status_code == 403


def test_buttons_slider_and_keys_step_through_the_loading_order(loaded: Loaded, chromium: str, tmp_path: Path) -> None:
    total = len(loaded.placements)
    with DevTools(chromium, tmp_path / "profile") as browser:
        page = browser.open(loaded.link)
        browser.wait_for(page, "document.getElementById('current')?.dataset.ready === '1'")
        assert browser.evaluate(page, "window.packingView.count") == total
        assert 0 < browser.evaluate(page, "window.packingView.readyMs") < 30_000

        def after(action: str) -> tuple[int, int, str]:
            browser.evaluate(page, action)
            return browser.evaluate(  # type: ignore[no-any-return]
                page, "[packingView.count, Number(document.getElementById('current').dataset.boxes),"
                      " document.getElementById('current').textContent]")

        click = "document.getElementById('{}').click()"
        assert after(click.format("previous"))[:2] == [total - 1, total - 1]
        assert after(click.format("previous"))[:2] == [total - 2, total - 2]
        count, _, text = after(click.format("next"))
        assert count == total - 1 and f"#{total - 1} {loaded.placements[total - 2]['box_id']}" in text
        slide = "const s = document.getElementById('step'); s.value = '{}'; s.dispatchEvent(new Event('input'))"
        assert after(slide.format(3))[:2] == [3, 3]
        assert after("document.dispatchEvent(new KeyboardEvent('keydown', {key: 'ArrowRight'}))")[:2] == [4, 4]
        assert after("document.dispatchEvent(new KeyboardEvent('keydown', {key: 'ArrowLeft'}))")[:2] == [3, 3]
        assert browser.evaluate(page, "location.hash") == "#step=3"
        for _ in range(5):
            browser.evaluate(page, click.format("previous"))
        assert after(click.format("previous"))[:2] == [0, 0]  # never below nothing loaded
        # the picture links follow the step and carry the link's signature
        links = browser.evaluate(page, "[...document.querySelectorAll('#pictures a')].map(a => a.href)")
        assert len(links) == 2 and all("upto=0" in u and "signature=" in u for u in links)


@pytest.mark.parametrize(("page", "rendered"), [("/docs", 'class="opblock-tag'), ("/redoc", "Render Container")])
def test_docs_render_with_no_host_but_the_service(
    loaded: Loaded, chromium: str, tmp_path: Path, page: str, rendered: str
) -> None:
    # every other host name fails to resolve (chromium.FLAGS), so the page draws from /static/vendor or not at all
    dom = dump_dom(chromium, tmp_path / "profile", loaded.server.base + page, budget_ms=15000)
    assert rendered in dom, dom[-2000:]
    assert "/v1/shipments/{shipment_id}/containers/{container}/render.svg" in dom


def test_each_container_is_drawn_at_its_own_types_size(tmp_path: Path, chromium: str) -> None:
    types = [
        {"name": "crate", "length": 80, "width": 45, "height": 45, "cost": 2.0},
        {"name": "carton", "length": 40, "width": 30, "height": 30, "cost": 1.0},
    ]
    server = launch(f"sqlite:///{tmp_path / 'types.db'}", tmp_path / "server.log", PACKING_VIEW_LINK_SECRET=SECRET)
    try:
        with httpx.Client(base_url=server.base, headers=AUTH_A, timeout=30) as c:
            sid = c.post("/v1/shipments", json={"container_types": types, "max_containers": 4}).json()["id"]
            for n, size in enumerate([(30, 20, 20), (60, 40, 40)], start=1):
                body = {"box_id": f"B{n}", "size": dict(zip(("length", "width", "height"), size, strict=True))}
                assert c.post(f"/v1/shipments/{sid}/placements", json=body).status_code == 201
            kinds = c.get(f"/v1/shipments/{sid}").json()["container_kinds"]
            link = c.post(f"/v1/shipments/{sid}/view-links").json()["url"]
        assert kinds == ["carton", "crate"]  # the cheapest type that holds each opening box
        with DevTools(chromium, tmp_path / "profile") as browser:
            page = browser.open(link)
            browser.wait_for(page, "document.getElementById('current')?.dataset.ready === '1'")
            assert browser.evaluate(page, "window.packingView.containers") == [[40, 30, 30], [80, 45, 45]]
            assert browser.evaluate(page, "window.packingView.count") == 2
    finally:
        server.stop()
