"""Policy "forecast" over HTTP, on SQLite and PostgreSQL: a truck of a few kinds answers exactly as the
policy does in process (training.evaluate's run), also when a second app with an empty cache and an
empty plan memo takes the shipment over halfway, and the log replays under the independent checker."""

from __future__ import annotations

from typing import Any

import pytest

from service.engine import Box, ShipmentState
from service.planning.forecast import Forecast
from service.policies import DEFAULT_POLICY
from service.policies.models import DEFAULT_MODELS_DIR
from tests.api.helpers import AUTH_A, new_shipment
from tests.api.test_placements import replay_log
from tests.checker import GivenBox
from tests.planning.test_forecast import TRUCK, small_truck
from training.evaluate import policy_factory


def _body(n: int, box: Box) -> dict[str, Any]:
    return {"box_id": f"b{n}", "size": {"length": box.length, "width": box.width, "height": box.height},
            "vertical": sorted(box.vertical)}


@pytest.mark.parametrize("name", [None, "packman"])
def test_a_truck_over_http_answers_as_in_process_across_apps(client_for: Any, db_url: str, name: str | None) -> None:
    """The default policy (forecast, named by no request) and PackMan, which follows the same plan and
    decides by its model what the plan does not."""
    boxes = small_truck(50)
    # in process: where each box goes, None where it fits nowhere
    policy = Forecast() if name is None else policy_factory(name)()
    state = ShipmentState(TRUCK, 1, "corners")
    expected: list[tuple[int, ...] | None] = []
    followed = 0
    for b in boxes:
        followed += isinstance(policy, Forecast) and policy.follows(state, b) is not None
        p = policy.choose(state, b)
        expected.append(None if p is None else (p.x, p.y, p.z, p.dx, p.dy, p.dz))
        if p is not None:
            state.place(p, b)
    # the towers and the plan decide most of the 20 boxes placed (towers.py, forecast.py)
    assert followed >= 8
    # the committed models (the in-process factory loads the registry's default, as the app does)
    models = {} if name is None else {"models_dir": DEFAULT_MODELS_DIR}
    first = client_for(db_url, **models)
    container = {"length": TRUCK.length, "width": TRUCK.width, "height": TRUCK.height}
    named = {} if name is None else {"policy": name}
    sid = new_shipment(first, container=container, max_containers=1, **named)["id"]
    second = None
    placed: list[GivenBox] = []
    for n, b in enumerate(boxes):
        if n == len(boxes) // 2:
            second = client_for(db_url, **models)  # another process's view: nothing cached, nothing memoised
        c = first if second is None else second
        r = c.post(f"/v1/shipments/{sid}/placements", json=_body(n, b), headers=AUTH_A)
        if expected[n] is None:
            assert r.status_code == 422 and r.json()["type"].endswith("no-feasible-position"), r.text
            continue
        assert r.status_code == 201, r.text
        got = r.json()
        assert (got["position"]["x"], got["position"]["y"], got["position"]["z"],
                got["extent"]["x"], got["extent"]["y"], got["extent"]["z"]) == expected[n]
        placed.append(GivenBox(b.length, b.width, b.height, frozenset(b.vertical)))
    assert second is not None and len(placed) >= 20
    body = replay_log(second, sid, placed)
    assert body["policy"] == (name or DEFAULT_POLICY) and DEFAULT_POLICY == "forecast"
