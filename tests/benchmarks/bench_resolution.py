"""What a grid resolution costs: fill and decision time of parcels measured in millimetres.

    .venv/bin/python tests/benchmarks/bench_resolution.py [--episodes 5] [--resolutions 2,5,10,20,40]

The parcels of the evaluation's parcel flow (training.datasets.parcel_episodes: 250 parcels per
episode, 30 % this-side-up) given real sizes: each side in mm with one decimal, drawn uniformly in
the centimetre below the generator's (a 37 cm side becomes 360.0-369.9 mm), on 1200 x 800 x 1500 mm
pallets. Each resolution puts them on its grid as the service does (service.engine.units: boxes
rounded up, the pallet down) and packs them online with the default policy (support: --support).
Printed per resolution: grid cells, pallets used, the true fill (the parcels' real volume / (pallets x
the pallet's real volume)), the volume the rounding adds to the parcels, decision p50 / p99 ms.

A script, never a timed test: it prints what it measured and asserts nothing. Timings depend on
the machine's load.
"""

from __future__ import annotations

import argparse
import statistics
from decimal import Decimal

import numpy as np

from service.engine import Box, ContainerSpec, Grid
from service.policies import DEFAULT_POLICY
from training.datasets import Episode, parcel_episodes
from training.evaluate import evaluate, policy_factories

PALLET_MM = (1200, 800, 1500)


def real_parcels(episodes: int, seed: int) -> list[list[tuple[tuple[Decimal, Decimal, Decimal], frozenset[str]]]]:
    """Per episode, each parcel's (length, width, height) in mm (one decimal) and its vertical."""
    out = []
    for e, episode in enumerate(parcel_episodes(episodes, seed=seed)):
        rng = np.random.default_rng([seed, e, 13])
        parcels = []
        for box in episode.boxes:
            sides = tuple(Decimal(int(100 * s - rng.integers(0, 100))) / 10 for s in box.sides)
            parcels.append((sides, box.vertical))
        out.append(parcels)
    return out  # type: ignore[return-value]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resolutions", default="1,2,5,10,20,40", help="cell sides in mm, comma-separated")
    parser.add_argument("--support", default="corners", help="the support rule: corners, full or none")
    args = parser.parse_args()
    flows = real_parcels(args.episodes, args.seed)
    real_pallet = float(np.prod(PALLET_MM))
    print(f"{args.episodes} episodes x 250 parcels, pallet {'x'.join(map(str, PALLET_MM))} mm, {DEFAULT_POLICY}, "
          f"support {args.support}\n")
    print("| resolution (mm) | grid cells | pallets per episode | true fill % | rounding adds % volume "
          "| unplaced | ms p50 | ms p99 |")
    print("|---|---|---|---|---|---|---|---|")
    for text in args.resolutions.split(","):
        grid = Grid.of("mm", float(text))
        cells = [grid.container_cells(n, s) for n, s in zip(("length", "width", "height"), PALLET_MM, strict=True)]
        pallet = ContainerSpec(*cells)
        episodes, real_volume, grid_volume = [], 0.0, 0
        for e, parcels in enumerate(flows):
            boxes = []
            for sides, vertical in parcels:
                length, width, height = (grid.box_cells("side", s) for s in sides)
                boxes.append(Box(length, width, height, vertical))
                real_volume += float(sides[0] * sides[1] * sides[2])
            grid_volume += sum(b.volume for b in boxes)
            episodes.append(Episode(f"parcels-mm-{e}", pallet, 16, tuple(boxes)))
        result = evaluate(policy_factories([DEFAULT_POLICY]), episodes, args.support).policies[DEFAULT_POLICY]
        used = sum(r.containers_used for r in result.episodes)
        unplaced = sum(r.boxes_unplaced for r in result.episodes)
        times = result.decision_ms
        cell = float(grid.resolution) ** 3
        print(
            f"| {text} | {cells[0]}x{cells[1]}x{cells[2]} | {used / len(episodes):.2f} "
            f"| {100 * real_volume / (used * real_pallet):.1f} | {100 * (grid_volume * cell / real_volume - 1):.1f} "
            f"| {unplaced} | {statistics.median(times):.3f} | {float(np.percentile(times, 99)):.3f} |"
        )


if __name__ == "__main__":
    main()
