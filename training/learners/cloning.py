"""Behavioural cloning: the cut generator's perfect packings, or the planner's choices, cloned.

    python -m training.learners.cloning --expert perfect --frames 1      # default budget 30 min on this CPU
    python -m training.learners.cloning --expert perfect --frames 4 --minutes 3
    python -m training.learners.cloning --expert planner --frames 4 --minutes 3

Experts (the seed's "episode with the optimal actions for 100 % packing", and a planner):
- "perfect": the guillotine cut behind a cut episode (training.datasets.cut_packing records where each
  piece lies) placed bottom-up (by container, resting level, generation order): every step is feasible
  and the episode ends at 100 % fill in 10 containers. The box is shown with its sides in a random order
  (as the shuffled episodes give them), so the orientation is a real choice.
- "planner": service.planning.lookahead with feature_score (the box in hand, the next 5 boxes known:
  the planner the service serves) playing training cut episodes; its states are its own trajectory.

Input: the top view of the container the expert used (`frames` = 1), or its last four frames (the top
views before each of the last three placements in that container, and now: the seed's "past four
frames" as channels of an image, not linearised), max-pooled to 32 x 24, heights / H; plus the box's
fitting orientations (training.env.position_observation's slots) and, with frames > 1, the extents of
the last frames - 1 boxes placed in that container, concatenated before the final layers (the seed's
"dimensions of past four boxes"). Output: the action of training.env.decode_position: (i, j) in
[-1, 1]^2 (MSE, the seed's loss) and the orientation (cross-entropy over the fitting ones).

Served (`common.PositionPolicy`, deterministic): in the target container (training.anchors), the net's
cell; "no correction": an infeasible cell discards the box; "correction" (the seed's): the best-S
feasible anchor within +-5 cells, else the reference WallE's choice (its fallback rate is reported).
Validation: on validation seeds, the position error in cells and the orientation accuracy on the
expert's states, and the share of predicted cells that are feasible as given there.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from service import planning
from service.engine import Box, Placement, ShipmentState, Support, kernels, warm_up
from service.policies import FeatureScore
from training.anchors import container_heights, placement_at, pooled_view
from training.datasets import Episode, cut_packing
from training.env import (
    MAX_ORIENTATIONS,
    PositionRules,
    decode_position,
    encode_position,
    fitting_index,
    orientation_slots,
)
from training.seeds import TRAIN_SEED_MIN, VAL_SEED, SeedOverlap, check_training_seeds

from .common import (
    Budget,
    CsvLog,
    PositionPolicy,
    curve_png,
    learner_episode,
    learner_validation,
    mean_fill,
    parse_args,
    run_folder,
    seed_everything,
    write_json,
)

EXPERTS = ("perfect", "planner")
GRID = (32, 24)
SLOTS = 4 * MAX_ORIENTATIONS


@dataclass
class Args:
    expert: str = "perfect"
    """"perfect" (the cut's own packing, bottom-up) or "planner" (look-ahead over feature_score)."""
    frames: int = 1
    """Top views in the input: 1 (now) or 4 (the seed's past four frames and boxes)."""
    minutes: float = 30.0
    """Training wall-time budget (demonstrations excluded); about 30 min is the documented default."""
    steps: int = 0
    """Stop after this many minibatches instead (0: only the time budget)."""
    episodes: int = 30
    """Demonstration episodes (cut, training seeds)."""
    base_seed: int = 50_000
    """Demonstration episode i uses dataset seed base_seed + i."""
    val_episodes: int = 2
    """Validation episodes (training.seeds' validation seeds)."""
    lr: float = 1e-3
    """Adam learning rate."""
    batch: int = 64
    """Minibatch size."""
    eval_every: int = 500
    """Minibatches between validations."""
    seed: int = 0
    """Seed of python, numpy and torch (the shown side order, init, minibatches)."""
    threads: int = 1
    """torch threads (the machine is shared)."""
    out: str = ""
    """Run folder (default runs/bc-<expert>-f<frames>-<UTC time>)."""


# -- input -------------------------------------------------------------------------------------------


def frames_of(state: ShipmentState, c: int, n: int) -> list[np.ndarray]:
    """Container c's top views before each of its last n - 1 placements and now (oldest first; an empty
    container's zeros where it had fewer), replayed from the state's placements."""
    spec = state.container
    hm = np.zeros((spec.length, spec.width), dtype=np.int32)
    mine = [p for p in state.placements if p.container == c]
    history = [hm.copy()]
    for p in mine:
        kernels.apply_box(hm, p.x, p.y, p.dx, p.dy, p.z + p.dz)
        history.append(hm.copy())
    history = history[-n:]
    return [history[0]] * (n - len(history)) + history


def clone_input(state: ShipmentState, c: int, box: Box, frames: int) -> np.ndarray:
    """float32 flat: frames x GRID views, then the box's orientation slots, then (frames > 1) the
    extents / (L, W, H) of the last frames - 1 boxes placed in container c (zeros where fewer)."""
    spec = state.container
    if frames == 1:
        views = [pooled_view(container_heights(state, c), spec.height, GRID)]
    else:
        views = [pooled_view(hm, spec.height, GRID) for hm in frames_of(state, c, frames)]
    slots = orientation_slots(state, box)
    past = np.zeros((frames - 1, 3), dtype=np.float32)
    mine = [p for p in state.placements if p.container == c][-(frames - 1):] if frames > 1 else []
    for t, p in enumerate(mine[::-1]):
        past[t] = (p.dx / spec.length, p.dy / spec.width, p.dz / spec.height)
    return np.concatenate([np.stack(views).reshape(-1), slots, past.reshape(-1)]).astype(np.float32)


class CloneNet(nn.Module):
    """Conv over the frames, the box vector joined before the final layers; out: (i, j) and orientation logits."""

    def __init__(self, frames: int):
        super().__init__()
        self.frames = frames
        self.conv = nn.Sequential(
            nn.Conv2d(frames, 16, 3, padding=1), nn.ReLU(),
            nn.Conv2d(16, 32, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(32, 32, 3, stride=2, padding=1), nn.ReLU(),
        )
        flat = 32 * ((GRID[0] + 3) // 4) * ((GRID[1] + 3) // 4)
        self.extra = SLOTS + 3 * (frames - 1)
        self.head = nn.Sequential(nn.Linear(flat + self.extra, 256), nn.ReLU(), nn.Linear(256, 2 + MAX_ORIENTATIONS))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n_view = self.frames * GRID[0] * GRID[1]
        views = x[:, :n_view].reshape(-1, self.frames, *GRID)
        extra = x[:, n_view:]
        h = self.head(torch.cat([self.conv(views).flatten(1), extra], dim=1))
        mask = extra[:, 3:SLOTS:4] > 0  # the slots' "present" flags
        logits = h[:, 2:].masked_fill(~mask, -1e9)
        return torch.tanh(h[:, :2]), logits

    @torch.no_grad()
    def action(self, x: np.ndarray) -> np.ndarray:
        """The action in [-1, 1]^3 (decode_position's): the cell, and the centre of the chosen orientation's slice."""
        pos, logits = self(torch.from_numpy(x).unsqueeze(0))
        n = int((x[self.frames * GRID[0] * GRID[1] :][3:SLOTS:4] > 0).sum())
        o = int(logits[0].argmax())
        return np.array([float(pos[0, 0]), float(pos[0, 1]), 2 * (o + 0.5) / n - 1], dtype=np.float32)


# -- demonstrations ----------------------------------------------------------------------------------


@dataclass
class Demo:
    inputs: np.ndarray
    """float32 (N, input length)."""
    targets: np.ndarray
    """float32 (N, 2): the expert's (i, j) as actions."""
    orients: np.ndarray
    """int64 (N,): the expert's fitting-orientation index."""
    cells: list[tuple[ShipmentState, int, Box, Placement]] | None = None
    """Validation only: the state (a copy), container, box and expert placement of each step."""


def _record(rows: list[Any], state: ShipmentState, box: Box, p: Placement, frames: int, keep: bool) -> None:
    act = encode_position(p, state, box)
    o = fitting_index(state, box, (p.dx, p.dy, p.dz))
    rows.append((clone_input(state, p.container, box, frames), act[:2], o, (state.copy(), p.container, box, p)
                 if keep else None))


def perfect_demo(seed: int, frames: int, rng: np.random.Generator, keep: bool = False) -> list[Any]:
    """The cut's own packing of dataset seed `seed`, bottom-up, each box shown with its sides shuffled."""
    if seed < TRAIN_SEED_MIN:
        raise SeedOverlap(f"demonstration seeds must be >= {TRAIN_SEED_MIN}, got {seed}")
    episode = learner_episode("cut", seed)
    state = ShipmentState(episode.container, episode.max_containers, Support.CORNERS)
    rows: list[Any] = []
    for piece in cut_packing(seed):
        sides = [piece.dx, piece.dy, piece.dz]
        shown = [sides[i] for i in rng.permutation(3)]
        box = Box(*shown)
        o = fitting_index(state, box, (piece.dx, piece.dy, piece.dz))
        p = placement_at(state, piece.c, box, o, piece.x, piece.y)
        assert p is not None and p.z == piece.z, "the bottom-up perfect packing is feasible step by step"
        _record(rows, state, box, p, frames, keep)
        state.place(p)
    return rows


def planner_demo(episode: Episode, frames: int, keep: bool = False) -> list[Any]:
    """The look-ahead planner over feature_score (5 upcoming boxes) playing `episode`."""
    state = ShipmentState(episode.container, episode.max_containers, Support.CORNERS)
    policy = FeatureScore()
    rows: list[Any] = []
    boxes = episode.boxes
    for i, box in enumerate(boxes):
        p = planning.lookahead(policy, state, box, boxes[i + 1 : i + 6])
        if p is None:
            continue
        _record(rows, state, box, p, frames, keep)
        state.place(p)
    return rows


def demos(args: Args, seeds: Sequence[int], rng: np.random.Generator, keep: bool = False) -> Demo:
    rows: list[Any] = []
    for s in seeds:
        if args.expert == "perfect":
            rows += perfect_demo(s, args.frames, rng, keep)
        else:
            rows += planner_demo(learner_episode("cut", s), args.frames, keep)
    return Demo(np.stack([r[0] for r in rows]), np.stack([r[1] for r in rows]).astype(np.float32),
                np.array([r[2] for r in rows], dtype=np.int64), [r[3] for r in rows] if keep else None)


# -- training -------------------------------------------------------------------------------------------


def loss_of(net: CloneNet, x: torch.Tensor, target: torch.Tensor, orient: torch.Tensor) -> torch.Tensor:
    pos, logits = net(x)
    return ((pos - target) ** 2).sum(dim=1).mean() + nn.functional.cross_entropy(logits, orient)


@torch.no_grad()
def validate(net: CloneNet, val: Demo) -> dict[str, float]:
    """Position error in cells and orientation accuracy against the expert, and the share of predicted
    cells feasible as given, on the expert's validation states."""
    net.eval()
    x = torch.from_numpy(val.inputs)
    pos, logits = net(x)
    pred_o = logits.argmax(1).numpy()
    loss = float(loss_of(net, x, torch.from_numpy(val.targets), torch.from_numpy(val.orients)))
    errors, feasible = [], []
    assert val.cells is not None
    for t, (state, c, box, p) in enumerate(val.cells):
        action = np.array([pos[t, 0], pos[t, 1], 0.0], dtype=np.float32)
        ext, _ = state.fitting_extents(box)
        action[2] = 2 * (pred_o[t] + 0.5) / len(ext) - 1
        o, px, py = decode_position(action, state, box)
        errors.append(abs(px - p.x) + abs(py - p.y))
        feasible.append(placement_at(state, c, box, o, px, py) is not None)
    net.train()
    return {"val_loss": loss, "val_cell_error": float(np.mean(errors)),
            "val_exact": float(np.mean(np.array(errors) == 0)), "val_orient_acc": float((pred_o == val.orients).mean()),
            "val_feasible": float(np.mean(feasible))}


def train(args: Args) -> Path:
    if args.expert not in EXPERTS:
        raise ValueError(f"expert must be one of {EXPERTS}, got {args.expert!r}")
    if args.frames < 1:
        raise ValueError("frames must be >= 1")
    check_training_seeds(args.base_seed, args.episodes, 0)
    rng = seed_everything(args.seed, args.threads)
    out = run_folder(args.out, f"bc-{args.expert}-f{args.frames}")
    write_json(out / "args.json", dataclasses.asdict(args))
    warm_up()
    data = demos(args, [args.base_seed + i for i in range(args.episodes)], rng)
    val = demos(args, [VAL_SEED + i for i in range(args.val_episodes)], rng, keep=True)
    print(f"demonstrations: {len(data.inputs)} training steps, {len(val.inputs)} validation steps", flush=True)
    net = CloneNet(args.frames)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    x_all, y_all, o_all = (torch.from_numpy(a) for a in (data.inputs, data.targets, data.orients))
    log = CsvLog(out / "log.csv")
    budget = Budget(args.minutes, args.steps)
    step, losses, best = 0, [], float("inf")
    while not budget.over(step):
        idx = torch.from_numpy(rng.integers(0, len(x_all), size=args.batch))
        loss = loss_of(net, x_all[idx], y_all[idx], o_all[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
        step += 1
        if step % args.eval_every == 0 or budget.over(step):
            row = {"step": step, "seconds": round(budget.elapsed, 1), "loss": float(np.mean(losses)),
                   **validate(net, val)}
            losses = []
            log.write(row)
            print(row, flush=True)
            if row["val_loss"] < best:
                best = row["val_loss"]
                save(out / "best.pt", net, args)
    log.close()
    save(out / "last.pt", net, args)
    curve_png(log.rows, "step", [("loss", "training loss"), ("val_loss", "validation loss")],
              out / "learning_curve.png",
              f"behavioural cloning: {args.expert}, {args.frames} frame(s)", "MSE + CE")
    write_json(out / "summary.json", {"steps": step, "seconds": budget.elapsed, "best_val_loss": best,
                                      "demo_steps": len(data.inputs), "last": log.rows[-1] if log.rows else None})
    return out


def save(path: Path, net: CloneNet, args: Args) -> None:
    torch.save({"state_dict": net.state_dict(), "args": dataclasses.asdict(args)}, path)


def policy_from(path: Path, correction: bool, name: str) -> PositionPolicy:
    """The clone served: correction = snap +-5 then the reference WallE; without it an infeasible cell discards."""
    blob = torch.load(path, weights_only=False)
    frames = int(blob["args"]["frames"])
    net = CloneNet(frames)
    net.load_state_dict(blob["state_dict"])
    net.eval()
    rules = PositionRules("discard", 1, 5 if correction else 0)
    return PositionPolicy(lambda obs, explore: net.action(obs), rules, name, fallback=correction,
                          observe=lambda state, c, box: clone_input(state, c, box, frames))


def validation_fill(path: Path, episodes: int = 1) -> dict[str, Any]:
    """Fill of the served clone, with and without correction, on cut validation episodes."""
    out: dict[str, Any] = {}
    eps = learner_validation("cut", episodes)
    for correction in (False, True):
        policy = policy_from(path, correction, "bc")
        out["corrected" if correction else "plain"] = {"fill": mean_fill(policy, eps), **policy.tally.rates()}
    return out


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(Args, argv, "python -m training.learners.cloning", __doc__.split("\n\n")[0])
    print(f"wrote {train(args)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
