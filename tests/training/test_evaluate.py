"""The evaluation harness: its numbers agree with each other and with an independent replay, the
episode protocol (stop at the first unplaced box or go on) holds, and the CLI writes JSON and PNG."""

from __future__ import annotations

import dataclasses
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from service.engine import Box, ContainerSpec, Placement, ShipmentState
from service.policies import WallE, make_policy
from tests.checker import GivenBox, replay
from training.datasets import Episode, cut_episodes, rs_episodes
from training.datasets import episodes as dataset
from training.evaluate import (
    EpisodeResult,
    PolicyError,
    evaluate,
    load_episodes,
    main,
    policy_factories,
    policy_factory,
    run_episode,
)

SMALL_CUT = ContainerSpec(20, 15, 15)
POLICIES = ("first_fit", "floor_building", "column_building", "walle", "walle:cells")


def small_cut_episodes() -> list[Episode]:
    return list(cut_episodes(2, seed=3, n_containers=2, container=SMALL_CUT, max_containers=4, min_side=3, max_side=8))


def check_consistent(ep: Episode, r: EpisodeResult, support: str) -> None:
    """Every number of one episode's result against the others and against the checker's replay."""
    v = ep.container.volume
    assert r.container_volume == v
    assert r.box_volume == ep.box_volume
    assert r.boxes_total == len(ep.boxes)
    assert r.boxes_offered == r.boxes_placed + r.boxes_unplaced
    assert r.boxes_placed == len(r.placements) == len(r.placed_indices)
    assert r.placed_volume == sum(p.volume for p in r.placements)
    assert r.placed_volume == sum(ep.boxes[i].volume for i in r.placed_indices)
    assert r.fill * r.containers_used * v == pytest.approx(r.placed_volume)
    assert 0 <= r.fill <= 1
    assert r.containers_used == (1 + max(p.container for p in r.placements) if r.placements else 0)
    assert r.containers_used <= ep.max_containers
    if ep.optimum is None:
        assert r.competitive_ratio is None
    else:
        assert r.competitive_ratio == pytest.approx(r.containers_used / ep.optimum)
    # the placements are legal under the independent checker, for the very boxes they came from
    given = [GivenBox(ep.boxes[i].length, ep.boxes[i].width, ep.boxes[i].height, ep.boxes[i].vertical)
             for i in r.placed_indices]
    replay(
        (ep.container.length, ep.container.width, ep.container.height),
        [(p.container, p.x, p.y, p.z, p.dx, p.dy, p.dz) for p in r.placements],
        support=support, max_containers=ep.max_containers, boxes=given,
    )


@pytest.mark.parametrize("support", ["corners", "none"])
def test_small_cut_numbers_are_consistent(support: str) -> None:
    eps = small_cut_episodes()
    results = evaluate(policy_factories(POLICIES), eps, support, keep_placements=True)
    assert list(results.policies) == list(POLICIES)
    for name, pr in results.policies.items():
        assert len(pr.episodes) == len(eps)
        for ep, r in zip(eps, pr.episodes, strict=True):
            assert r.episode == ep.name
            check_consistent(ep, r, support)
            assert r.boxes_offered == len(ep.boxes)  # cut goes on past an unplaced box
            assert ep.optimum is not None
            assert r.boxes_unplaced > 0 or r.containers_used >= ep.optimum
        s = pr.summary()
        assert s["policy"] == name
        assert s["decisions"] == pr.decision_ms.size == sum(r.boxes_offered for r in pr.episodes)
        assert np.all(pr.decision_ms >= 0)
        assert s["decision_ms_p50"] <= s["decision_ms_p99"] <= pr.decision_ms.max()
        assert s["containers_used_mean"] == pytest.approx(np.mean([r.containers_used for r in pr.episodes]))
        assert s["fill_mean"] == pytest.approx(np.mean([r.fill for r in pr.episodes]))
        assert s["competitive_ratio_mean"] == pytest.approx(np.mean([r.containers_used / 2 for r in pr.episodes]))
        assert s["boxes_unplaced_mean"] == pytest.approx(np.mean([r.boxes_unplaced for r in pr.episodes]))


def test_rs_stops_at_the_first_unplaced_box() -> None:
    eps = list(rs_episodes(3, seed=1))
    results = evaluate(policy_factories(["first_fit", "walle"]), eps, "none", keep_placements=True)
    for pr in results.policies.values():
        for ep, r in zip(eps, pr.episodes, strict=True):
            check_consistent(ep, r, "none")
            assert r.boxes_unplaced <= 1
            if r.boxes_unplaced:
                # the last offered box is the one that fit nowhere; nothing after it was offered
                assert r.placed_indices == tuple(range(r.boxes_offered - 1))
            else:
                assert r.boxes_offered == len(ep.boxes)
            # 200 boxes of up to 5^3 never fit one 10^3 bin: every rs episode ends early
            assert r.boxes_offered < len(ep.boxes)
        assert pr.summary()["competitive_ratio_mean"] is None


def tiny_episode(stop: bool) -> Episode:
    # the 2x2x2 box fills the only container; the two unit cubes then fit nowhere
    boxes = (Box(2, 2, 2), Box(1, 1, 1), Box(1, 1, 1))
    return Episode("tiny", ContainerSpec(2, 2, 2), 1, boxes, optimum=1, stop_at_first_unplaced=stop)


def test_stop_or_go_on_after_an_unplaced_box() -> None:
    stopped, t_stopped = run_episode(WallE(), tiny_episode(stop=True))
    assert (stopped.boxes_offered, stopped.boxes_placed, stopped.boxes_unplaced) == (2, 1, 1)
    assert t_stopped.shape == (2,)
    went_on, t_went_on = run_episode(WallE(), tiny_episode(stop=False))
    assert (went_on.boxes_offered, went_on.boxes_placed, went_on.boxes_unplaced) == (3, 1, 2)
    assert t_went_on.shape == (3,)
    assert went_on.fill == 1.0 and went_on.competitive_ratio == 1.0


def test_a_box_larger_than_the_container_counts_as_unplaced() -> None:
    ep = Episode("oversize", ContainerSpec(2, 2, 2), 2, (Box(3, 1, 1), Box(1, 1, 1)))
    r, _ = run_episode(WallE(), ep)
    assert (r.boxes_offered, r.boxes_placed, r.boxes_unplaced) == (2, 1, 1)


def test_an_empty_episode_has_no_decisions() -> None:
    results = evaluate(policy_factories(["walle"]), [Episode("empty", ContainerSpec(2, 2, 2), 1, ())])
    s = results.policies["walle"].summary()
    assert (s["decisions"], s["decision_ms_p50"], s["fill_mean"], s["containers_used_mean"]) == (0, None, 0.0, 0.0)


class _Fixed:
    """A broken policy that always answers the same placement."""

    name = "fixed"

    def __init__(self, placement: Placement) -> None:
        self.placement = placement

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        return self.placement


def test_an_infeasible_placement_stops_the_evaluation() -> None:
    ep = Episode("two", ContainerSpec(4, 4, 4), 1, (Box(2, 2, 2), Box(2, 2, 2)))
    # the second answer overlaps the first box: the engine's place() refuses it
    with pytest.raises(PolicyError, match="box #1"):
        run_episode(_Fixed(Placement(0, 0, 0, 0, 2, 2, 2)), ep)


def test_an_extent_that_is_not_the_box_stops_the_evaluation() -> None:
    ep = Episode("wrong extent", ContainerSpec(4, 4, 4), 1, (Box(2, 2, 2),))
    with pytest.raises(PolicyError, match="not an orientation"):
        run_episode(_Fixed(Placement(0, 0, 0, 0, 1, 2, 2)), ep)


def test_thpack_orientation_limits_hold_and_the_run_goes_on() -> None:
    # BR boxes may not stand on every side: the checker gets each placement's own box
    eps = load_episodes("thpack1", 1, 0)
    results = evaluate(policy_factories(["first_fit", "walle"]), eps, "corners", keep_placements=True)
    for pr in results.policies.values():
        r = pr.episodes[0]
        check_consistent(eps[0], r, "corners")
        assert r.boxes_offered == len(eps[0].boxes)  # single container: skip a box, go on
        assert r.containers_used == 1 and r.competitive_ratio is None


def test_policy_names() -> None:
    cells = policy_factory("walle:cells")()
    assert isinstance(cells, WallE) and cells.search == "cells" and cells.containers == "in_order"
    lined = policy_factory("walle:lined_up")()
    assert isinstance(lined, WallE) and lined.containers == "lined_up" and lined.search == "points"
    with pytest.raises(ValueError, match="unknown policy"):
        policy_factory("best_fit")
    with pytest.raises(ValueError, match="twice"):
        policy_factories(["walle", "walle"])


def test_max_containers_override() -> None:
    eps = load_episodes("cut", 1, 0, max_containers=11)
    assert eps[0].max_containers == 11
    assert load_episodes("cut", 1, 0)[0].max_containers == 16
    with pytest.raises(ValueError):
        load_episodes("cut", 1, 0, max_containers=0)


def test_cli_writes_json_and_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "eval"
    rc = main(["--dataset", "rs", "--episodes", "3", "--support", "none", "--policies", "first_fit,walle",
               "--out", str(out), "--no-progress", "--save-placements"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "| first_fit | 3 |" in printed and "| walle | 3 |" in printed
    doc = json.loads((out / "results.json").read_text())
    assert doc["config"]["dataset"] == "rs" and doc["support"] == "none"
    assert set(doc["summary"]) == {"first_fit", "walle"}
    for name, episodes in doc["episodes"].items():
        assert len(episodes) == 3
        for e in episodes:
            assert e["fill"] * e["containers_used"] * e["container_volume"] == pytest.approx(e["placed_volume"])
            assert e["placed_volume"] == sum(dx * dy * dz for _c, _x, _y, _z, dx, dy, dz in e["placements"])
            assert e["competitive_ratio"] is None
        summary = doc["summary"][name]
        assert summary["fill_mean"] == pytest.approx(np.mean([e["fill"] for e in episodes]))
        assert summary["decisions"] == sum(e["boxes_offered"] for e in episodes)
        assert f"{100 * summary['fill_mean']:.1f}" in printed
    png = (out / "chart.png").read_bytes()
    assert png.startswith(b"\x89PNG\r\n\x1a\n") and len(png) > 10_000


def test_cli_refuses_bad_input_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "eval"
    assert main(["--dataset", "rs", "--episodes", "0", "--out", str(out), "--no-progress"]) == 2
    assert main(["--dataset", "nope", "--out", str(out), "--no-progress"]) == 2
    assert main(["--policies", "walle,best_fit", "--out", str(out), "--no-progress"]) == 2
    assert "unknown policy 'best_fit'" in capsys.readouterr().err
    assert not out.exists()


def test_cli_renders_each_final_container(tmp_path: Path) -> None:
    out, pictures = tmp_path / "eval", tmp_path / "pictures"
    rc = main(["--dataset", "cut", "--episodes", "2", "--policies", "first_fit,walle", "--out", str(out),
               "--no-progress", "--render", str(pictures)])
    assert rc == 0
    doc = json.loads((out / "results.json").read_text())
    for policy, episodes in doc["episodes"].items():
        files = sorted((pictures / policy).glob("*.svg"))
        assert len(files) == sum(e["containers_used"] for e in episodes)
        drawn = 0
        for path in files:
            root = ET.parse(path).getroot()
            seqs = [int(g.attrib["data-seq"]) for g in root.iter("{http://www.w3.org/2000/svg}g")
                    if g.get("class") == "box"]
            assert seqs == sorted(seqs)
            drawn += len(seqs)
        assert drawn == sum(e["boxes_placed"] for e in episodes)
    # the drawings go with a dataset run only
    assert main(["--suites", "cut", "--render", str(tmp_path / "no"), "--no-progress"]) == 2
    assert not (tmp_path / "no").exists()


@pytest.mark.parametrize("mode", ["online", "lookahead:3", "buffer:3", "order-free"])
def test_a_weighted_parcel_episode_keeps_payload_and_loads(mode: str) -> None:
    """The evaluation's weighted parcels, replayed by the checker with their weights and payload."""
    (ep,) = dataset("parcels-weighted", 1)
    ep = dataclasses.replace(ep, boxes=ep.boxes[:90])
    result, _ = run_episode(make_policy("feature_score"), ep, keep_placements=True, mode=mode)
    assert result.boxes_placed > 60
    boxes = [ep.boxes[n] for n in result.placed_indices]
    replay(
        (ep.container.length, ep.container.width, ep.container.height),
        [(p.container, p.x, p.y, p.z, p.dx, p.dy, p.dz) for p in result.placements],
        boxes=[GivenBox(*b.sides, b.vertical, b.weight, b.max_load) for b in boxes],
        max_weight=ep.container.max_weight,
    )


@pytest.mark.parametrize("mode", ["online", "order-free"])
def test_a_parcel_episode_with_pallet_types_counts_their_volume_and_cost(mode: str) -> None:
    (ep,) = dataset("parcels-types", 1)
    ep = dataclasses.replace(ep, boxes=ep.boxes[:60])
    result, _ = run_episode(make_policy("feature_score"), ep, mode=mode)
    assert result.boxes_placed == 60 and result.cost is not None and result.used_volume is not None
    assert result.used_volume >= result.placed_volume and 0 < result.fill <= 1
    assert result.cost >= 0.6 * result.containers_used
