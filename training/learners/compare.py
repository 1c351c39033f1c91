"""The README's table of the seed's other learners: each trained learner next to WallE, the default
heuristic and PackMan, on the same instances of the quality suites.

    python -m training.learners.compare --runs runs --out runs/compare          # every learner found
    python -m training.learners.compare --learners sac,sac+snap --suites cut,br1 --count 3

The references (walle, walle:cells, feature_score, packman) run through training.evaluate.run_suites,
the learners through training.evaluate.evaluate with the suites' own episodes, seed and support
(training.suites), the first `count` episodes of each suite (the suites' full counts take hours for
the slow learners on this CPU). A learner's model is read from <runs>/<folder>/best.pt (the folder
names the README's commands give with --out); a learner whose folder is missing is left out and
named. Besides the suite figure each learner row gets its served counters (common.Tally: feasible
first cells, corrections, fallbacks, discarded boxes) summed over every suite.

`--validation N` also plays N cut validation episodes (training.seeds' validation seeds) with every
learner and with feature_score: the registry rule ("served only if it beats the default heuristic on
validation seeds") is judged on those, and the verdict printed.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from service.policies import DEFAULT_POLICY, Policy
from training import plots
from training.env import PositionRules
from training.evaluate import evaluate, format_suite_table, policy_factory, run_suites, suite_cell
from training.suites import suite

from . import cloning, hierarchical, policy_gradient, stability_net
from .common import PositionPolicy, Tally, learner_validation, play

REFERENCES = ("walle", "walle:cells", DEFAULT_POLICY, "packman")
DEFAULT_SUITES = ("cut", "rs_none", "rs_corners", "rs_upright", "br1", "parcels")
DEFAULT_COUNTS = {"cut": 5, "rs_none": 20, "rs_corners": 20, "rs_upright": 20, "br1": 3, "parcels": 5}
"""Episodes per suite (the first ones of each suite's own list)."""

Builder = Callable[[Path], Policy]


def _tally_of(policy: Any) -> Tally:
    tally = getattr(policy, "tally", None)
    if isinstance(tally, Tally):
        return tally
    # the stability net's candidate generator: a decision whose proposals held a feasible anchor counts
    # as a feasible first answer; the others fell back to scoring every anchor
    decisions, fallbacks = getattr(policy, "decisions", 0), getattr(policy, "fallbacks", 0)
    return Tally(decisions=decisions, feasible_first=decisions - fallbacks, fallback=fallbacks)


def _clone(correction: bool) -> Builder:
    return lambda path: cloning.policy_from(path, correction, "bc")


def _random(rules: PositionRules, fallback: bool, name: str) -> Builder:
    """A control without a model: uniformly random actions under the same rules as a learner's row."""

    def build(path: Path) -> Policy:
        rng = np.random.default_rng(0)
        return PositionPolicy(lambda obs, explore: rng.uniform(-1, 1, 3), rules, name, fallback=fallback)

    return build


CONTROLS: dict[str, Builder] = {
    "control:random+snap": _random(PositionRules("retry", 3, 5), False, "random+snap"),
    "control:random+corr": _random(PositionRules("discard", 1, 5), True, "random+corr"),
}
"""Rows with no trained model: how much of a corrected learner's figure the correction alone gives
(random+snap is sac+snap's rules, random+corr the cloning rows' correction)."""

LEARNERS: dict[str, tuple[str, Builder]] = {
    "stability_net:classes": ("stability-classes", lambda p: stability_net.policy_from(p)),
    "stability_net:regression": ("stability-regression", lambda p: stability_net.policy_from(p)),
    "sac": ("sac", lambda p: policy_gradient.policy_from(p, PositionRules("retry", 3, 0), "sac")),
    "sac+snap": ("sac", lambda p: policy_gradient.policy_from(p, PositionRules("retry", 3, 5), "sac+snap")),
    "sac-trained-snap": ("sac-snap", lambda p: policy_gradient.policy_from(p, PositionRules("retry", 3, 5), "s")),
    "ddpg": ("ddpg", lambda p: policy_gradient.policy_from(p, PositionRules("retry", 3, 0), "ddpg")),
    "ddpg+snap": ("ddpg", lambda p: policy_gradient.policy_from(p, PositionRules("retry", 3, 5), "ddpg+snap")),
    "hierarchical:seed": ("hierarchical-seed", lambda p: hierarchical.policy_from(p)),
    "hierarchical:fill": ("hierarchical-fill", lambda p: hierarchical.policy_from(p)),
    **{name: ("", build) for name, build in CONTROLS.items()},
    **{
        f"bc:{expert}:f{frames}{'+corr' if corr else ''}": (f"bc-{expert}-f{frames}", _clone(corr))
        for expert in cloning.EXPERTS
        for frames in (1, 4)
        for corr in (False, True)
    },
}
"""Learner row name -> (run folder under --runs, how its best.pt becomes a served policy); a control has
no folder."""


def available(runs: Path, names: Sequence[str]) -> tuple[dict[str, Path], list[str]]:
    found, missing = {}, []
    for name in names:
        folder, _ = LEARNERS[name]
        path = runs / folder / "best.pt"
        if not folder or path.is_file():  # a control needs no model
            found[name] = path
        else:
            missing.append(name)
    return found, missing


def learner_cells(
    name: str, path: Path, suites: Sequence[str], counts: dict[str, int]
) -> tuple[dict[str, dict[str, Any]], Tally]:
    """One learner over the suites: {suite: cell} (training.evaluate.suite_cell) and its summed Tally."""
    _, build = LEARNERS[name]
    made: list[Policy] = []

    def factory() -> Policy:
        policy = build(path)
        made.append(policy)
        return policy

    cells = {}
    for suite_name in suites:
        s = suite(suite_name)
        result = evaluate({name: factory}, s.episodes(count=counts[suite_name]), s.support)
        cells[suite_name] = suite_cell(result.policies[name], s.metric)
    tally = Tally()
    for policy in made[1:] if made else []:  # made[0] is evaluate's untimed warm-up decision
        tally.add(_tally_of(policy))
    return cells, tally


def placed_share(cell: dict[str, Any]) -> float | None:
    """Boxes placed / boxes offered, in %: a learner that discards boxes uses fewer containers, so the
    cut ratio and the fill alone would flatter it."""
    placed, unplaced = cell.get("boxes_placed_mean"), cell.get("boxes_unplaced_mean")
    if placed is None or unplaced is None or placed + unplaced == 0:
        return None
    return 100 * placed / (placed + unplaced)


def format_table(cells: dict[str, dict[str, dict[str, Any]]], suite_names: Sequence[str]) -> str:
    """training.evaluate's suite table plus, for the multi-container suites (cut, parcels), the share
    of the offered boxes that was placed."""
    base = format_suite_table(cells, [suite(s) for s in suite_names]).splitlines()
    extra = [s for s in suite_names if s in ("cut", "parcels")]
    header = base[0] + "".join(f" {suite(s).title.split()[0]} placed % |" for s in extra)
    rule = base[1] + "---|" * len(extra)
    rows = []
    for line, row in zip(base[2:], cells.values(), strict=True):
        shares = [placed_share(row[s]) for s in extra]
        rows.append(line + "".join(" - |" if v is None else f" {v:.1f} |" for v in shares))
    return "\n".join([header, rule, *rows])


def validation_check(found: dict[str, Path], episodes: int) -> dict[str, Any]:
    """Mean fill on cut validation episodes of every learner and of the default heuristic."""
    eps = learner_validation("cut", episodes)
    default = float(np.mean([play(policy_factory(DEFAULT_POLICY)(), ep, "corners").fill for ep in eps]))
    out: dict[str, Any] = {DEFAULT_POLICY: default}
    for name, path in found.items():
        _, build = LEARNERS[name]
        fill = float(np.mean([play(build(path), ep, "corners").fill for ep in eps]))
        out[name] = {"fill": fill, "beats_default": fill > default}
    return out


def merge(paths: Sequence[Path], out: Path) -> int:
    """One table from several runs of this script (e.g. the references and the learners in two processes)."""
    cells: dict[str, dict[str, dict[str, Any]]] = {}
    tallies: dict[str, Any] = {}
    validation: dict[str, Any] = {}
    counts: dict[str, int] = {}
    for path in paths:
        doc = json.loads(path.read_text())
        if counts and doc["counts"] != counts:
            print(f"error: {path} used other episode counts ({doc['counts']} against {counts})", file=sys.stderr)
            return 2
        counts = doc["counts"]
        cells.update(doc["results"])
        tallies.update(doc.get("tallies", {}))
        validation.update(doc.get("validation", {}))
    table = format_table(cells, list(counts))
    print(f"## learners and references, seed 0, episodes per suite {counts}\n\n{table}\n")
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(table + "\n")
    (out / "results.json").write_text(json.dumps({"counts": counts, "results": cells, "tallies": tallies,
                                                  "validation": validation}, indent=1, default=str))
    plots.suite_chart(cells, [suite(s) for s in counts], out / "chart.png")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m training.learners.compare", description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=Path, default=Path("runs"), help="folder holding the learners' run folders")
    parser.add_argument("--learners", default=",".join(LEARNERS), help="comma list: " + ", ".join(LEARNERS))
    parser.add_argument("--references", default=",".join(REFERENCES), help="comma list of training.evaluate names")
    parser.add_argument("--suites", default=",".join(DEFAULT_SUITES))
    parser.add_argument("--count", type=int, default=0, help="episodes per suite (0: DEFAULT_COUNTS)")
    parser.add_argument("--validation", type=int, default=2, help="cut validation episodes for the registry rule")
    parser.add_argument("--out", type=Path, default=Path("runs/compare"))
    parser.add_argument("--merge", type=Path, nargs="+", default=None,
                        help="only print the table of these results.json files together (rows in order)")
    args = parser.parse_args(argv)
    if args.merge:
        return merge(args.merge, args.out)
    suites = [s.strip() for s in args.suites.split(",") if s.strip()]
    names = [n.strip() for n in args.learners.split(",") if n.strip()]
    unknown = [n for n in names if n not in LEARNERS]
    if unknown:
        print(f"error: unknown learners {unknown}; known: {', '.join(LEARNERS)}", file=sys.stderr)
        return 2
    counts = {s: args.count or DEFAULT_COUNTS.get(s, 5) for s in suites}
    args.out.mkdir(parents=True, exist_ok=True)
    found, missing = available(args.runs, names)
    if missing:
        print(f"not trained (no best.pt): {', '.join(missing)}", flush=True)
    cells: dict[str, dict[str, dict[str, Any]]] = {}
    refs = [r.strip() for r in args.references.split(",") if r.strip()]
    for s in suites:
        for spec, row in run_suites(refs, [suite(s)], count=counts[s]).items():
            cells.setdefault(spec, {}).update(row)
        print(f"references done: {s}", flush=True)
    tallies: dict[str, dict[str, Any]] = {}
    for name, path in found.items():
        cells[name], tally = learner_cells(name, path, suites, counts)
        tallies[name] = {**tally.rates(), "decisions": tally.decisions}
        print(f"{name}: {tallies[name]}", flush=True)
        (args.out / "results.json").write_text(json.dumps({"counts": counts, "results": cells, "tallies": tallies},
                                                          indent=1, default=str))
    verdict = validation_check(found, args.validation) if args.validation else {}
    suite_list = [suite(s) for s in suites]
    table = format_table(cells, suites)
    print(f"## learners and references, seed 0, episodes per suite {counts}\n\n{table}\n")
    print("served counters:", json.dumps(tallies, indent=1))
    print("validation (cut, fill):", json.dumps(verdict, indent=1))
    (args.out / "results.json").write_text(json.dumps({"counts": counts, "results": cells, "tallies": tallies,
                                                      "validation": verdict}, indent=1, default=str))
    (args.out / "table.md").write_text(table + "\n")
    plots.suite_chart(cells, suite_list, args.out / "chart.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
