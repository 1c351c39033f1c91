"""The evaluation suites: their definitions, a small run of every kind through run_suites (its
figures checked against the episodes' own), the one-command CLI's table, JSON and PNG, and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from service.engine import Support
from training.evaluate import evaluate, format_suite_table, main, policy_factories, run_suites
from training.suites import SUITE_NAMES, SUITES, suite


def test_every_suite_of_the_quality_issue_is_defined() -> None:
    assert SUITE_NAMES == (
        "cut", "rs_none", "rs_corners", "rs_upright", "br1", "br2", "br3", "br4", "br5", "br6", "br7", "parcels",
        "parcels_weighted", "imm",
    )
    assert suite("parcels_weighted").dataset == "parcels-weighted" and suite("parcels_weighted").count == 20
    assert suite("rs_none").support is Support.NONE and suite("rs_upright").support is Support.CORNERS
    assert all(suite(f"br{n}").count == 100 for n in range(1, 8))
    assert suite("imm").count == 47 and suite("imm").metric == "containers"
    assert suite("cut").metric == "ratio"
    assert {s.metric for s in SUITES if s.name.startswith(("rs", "br", "parcels"))} == {"fill"}
    with pytest.raises(ValueError, match="unknown suite"):
        suite("br8")


def test_suite_episodes_are_what_they_say() -> None:
    upright = suite("rs_upright").episodes(count=2)
    assert all(b.vertical == frozenset({"height"}) for ep in upright for b in ep.boxes)
    assert all(ep.stop_at_first_unplaced for ep in upright)
    imm = suite("imm").episodes()
    assert len(imm) == 47 and all(ep.name.startswith("thpack9-") for ep in imm)
    br = suite("br3").episodes(count=3)
    assert [ep.name for ep in br] == ["thpack3-1", "thpack3-2", "thpack3-3"]
    parcels = suite("parcels").episodes(count=2)
    assert all((ep.container.length, ep.container.width, ep.container.height) == (120, 80, 150) for ep in parcels)


def test_run_suites_matches_a_direct_evaluation() -> None:
    names = ["cut", "rs_corners", "br1", "imm", "parcels"]
    cells = run_suites(["first_fit", "dbl"], [suite(n) for n in names], count=2)
    for policy in ("first_fit", "dbl"):
        for n in names:
            s = suite(n)
            direct = evaluate(policy_factories([policy]), s.episodes(count=2), s.support).policies[policy]
            eps = direct.episodes
            cell = cells[policy][n]
            if s.metric == "ratio":
                assert cell["value"] == pytest.approx(sum(e.containers_used / 10 for e in eps) / len(eps))
            elif s.metric == "fill":
                assert cell["value"] == pytest.approx(100 * sum(e.fill for e in eps) / len(eps))
            else:
                assert cell["value"] == sum(e.containers_used for e in eps)
            assert cell["unplaced_total"] == sum(e.boxes_unplaced for e in eps)
            assert cell["episodes"] == 2
    table = format_suite_table(cells, [suite(n) for n in names])
    lines = table.splitlines()
    assert lines[0].startswith("| policy | cut ratio | RS corners % | BR1 % | IMM total | parcels %")
    assert "BR mean" not in lines[0]  # only with all seven BR files
    assert [line.split("|")[1].strip() for line in lines[2:]] == ["first_fit", "dbl"]


def test_cli_runs_the_suites_and_writes_json_and_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "eval"
    rc = main(["--suites", "cut,rs_none", "--policies", "first_fit,feature_score", "--episodes", "1",
               "--out", str(out), "--no-progress", "--jobs", "2"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "| feature_score |" in printed and "| first_fit |" in printed
    doc = json.loads((out / "results.json").read_text())
    assert doc["config"]["suites"] == ["cut", "rs_none"]
    assert set(doc["results"]) == {"first_fit", "feature_score"}
    assert doc["results"]["feature_score"]["rs_none"]["episodes"] == 1
    assert doc["suites"]["rs_none"]["support"] == "none"
    assert (out / "chart.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--suites", "cut,br9"], "unknown suite"),
        (["--suites", "cut", "--support", "none"], "go with --dataset"),
        (["--suites", "cut", "--policies", "walle,best_fit"], "unknown policy"),
        (["--suites", "cut", "--episodes", "0"], "--episodes must be >= 1"),
        (["--suites", "cut", "--jobs", "0"], "--jobs must be >= 1"),
    ],
)
def test_cli_refuses_bad_suite_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    out = tmp_path / "eval"
    assert main([*argv, "--out", str(out), "--no-progress"]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()
