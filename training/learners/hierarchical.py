"""The hierarchical model: a macro agent picks the quadrant, a micro agent the sub-quadrant inside it, and
the cell is the best stability score there.

    python -m training.learners.hierarchical --reward seed      # default budget 30 min on this CPU
    python -m training.learners.hierarchical --reward fill --minutes 5

As in the seed's algorithm: macro state = the target container's top view and the box
(training.env.position_observation), action = one of 4 quadrants (halves of the length and of the
width); micro state = the top view of the chosen quadrant only and the box, action = one of its 4
sub-quadrants; the cell is argmax S (the reference WallE's score, every orientation) over the anchors
whose minimum corner lies in the sub-quadrant (training.anchors.best_in_window). No feasible anchor
there is an infeasible action. Rewards (training.env.PositionEnv): "seed", +1 feasible / -3 infeasible;
"fill", the step reward of training.rewards (eq. 2) / `penalty` for an infeasible action. Both agents
get the same reward, each stores <s, a, r, s'> in its own replay buffer.

Where the seed is silent: the seed's actions are discrete, so both agents are DQN (epsilon-greedy, as
its epsGreedy; target networks, Huber loss) rather than DDPG / SAC over a continuous output. The
micro agent's next state is the micro state of the next decision as taken. Infeasible actions follow
PositionRules (retry: the same box again up to `retries` tries, then it is discarded). Served
(`HierarchicalPolicy`), the (quadrant, sub-quadrant) pairs are tried best Q first (macro's best
quadrant, its micro ranking, then the next quadrant), up to `retries` pairs, then the box is
discarded.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from service.engine import Box, Placement, ShipmentState, warm_up
from training.anchors import best_in_window, target_container
from training.env import POSITION_OBS, PositionEnv, PositionRules, fitting_index, position_observation
from training.seeds import check_training_seeds

from .common import (
    Budget,
    CsvLog,
    Tally,
    curve_png,
    learner_validation,
    parse_args,
    run_folder,
    seed_everything,
    served_validation,
    write_json,
)
from .policy_gradient import mlp

Window = tuple[int, int, int, int]


@dataclass
class Args:
    reward: str = "seed"
    """"seed" (+1 feasible, -3 infeasible) or "fill" (eq. 2, `penalty` when infeasible)."""
    minutes: float = 30.0
    """Training wall-time budget; about 30 min is the documented default."""
    steps: int = 0
    """Stop after this many env steps instead (0: only the time budget)."""
    dataset: str = "cut"
    """Training dataset (training.seeds.TRAIN_DATASETS)."""
    base_seed: int = 40_000
    """Training episode i uses dataset seed base_seed + i."""
    max_episodes: int = 5_000
    """Training episodes at most."""
    retries: int = 3
    """Tries per box before it is discarded."""
    penalty: float = -0.02
    """"fill" reward of an infeasible action."""
    hidden: tuple[int, ...] = (128, 128)
    """Hidden widths of both Q-networks."""
    lr: float = 5e-4
    """Adam learning rate."""
    gamma: float = 0.9
    """Discount."""
    batch: int = 64
    """Minibatch size."""
    buffer: int = 50_000
    """Replay capacity per agent."""
    warmup: int = 1_000
    """Steps before learning starts."""
    train_every: int = 2
    """Env steps per update (of both agents)."""
    target_sync: int = 500
    """Updates between target-network copies."""
    eps_start: float = 1.0
    """Initial exploration probability."""
    eps_end: float = 0.05
    """Final exploration probability."""
    eps_steps: int = 20_000
    """Env steps over which eps decays linearly."""
    eval_every: int = 10_000
    """Env steps between validations."""
    val_episodes: int = 2
    """Validation episodes (training.seeds' validation seeds)."""
    seed: int = 0
    """Seed of python, numpy, torch and the env."""
    threads: int = 1
    """torch threads (the machine is shared)."""
    out: str = ""
    """Run folder (default runs/hierarchical-<reward>-<UTC time>)."""


def halves(lo: int, hi: int) -> tuple[tuple[int, int], tuple[int, int]]:
    mid = (lo + hi + 1) // 2
    return (lo, mid), (mid, hi)


def quadrant(window: Window, q: int) -> Window:
    """Quadrant q (0..3: q // 2 picks the half of the length, q % 2 the half of the width) of [x0, x1) x [y0, y1)."""
    x0, x1, y0, y1 = window
    xs, ys = halves(x0, x1), halves(y0, y1)
    (a, b), (c, d) = xs[q // 2], ys[q % 2]
    return a, b, c, d


def cell_in(state: ShipmentState, c: int, box: Box, window: Window) -> Placement | None:
    """The best-S feasible placement whose minimum corner lies in the window, or None."""
    x0, x1, y0, y1 = window
    if x1 <= x0 or y1 <= y0:
        return None
    return best_in_window(state, c, box, x0, x1 - 1, y0, y1 - 1)


@torch.no_grad()
def q_values(net: nn.Module, obs: np.ndarray) -> np.ndarray:
    """The 4 Q-values of one observation."""
    out: np.ndarray = net(torch.from_numpy(obs).unsqueeze(0))[0].numpy()
    return out


class QNets:
    """One level's Q-network, its target and optimiser."""

    def __init__(self, args: Args):
        self.net = mlp([POSITION_OBS, *args.hidden, 4])
        self.target = mlp([POSITION_OBS, *args.hidden, 4])
        self.target.load_state_dict(self.net.state_dict())
        self.opt = torch.optim.Adam(self.net.parameters(), lr=args.lr)
        self.obs = np.zeros((args.buffer, POSITION_OBS), dtype=np.float32)
        self.next = np.zeros((args.buffer, POSITION_OBS), dtype=np.float32)
        self.act = np.zeros(args.buffer, dtype=np.int64)
        self.rew = np.zeros(args.buffer, dtype=np.float32)
        self.done = np.zeros(args.buffer, dtype=np.float32)
        self.ptr = self.size = self.updates = 0
        self.args = args

    def add(self, obs: np.ndarray, act: int, rew: float, nxt: np.ndarray, done: bool) -> None:
        i = self.ptr
        self.obs[i], self.act[i], self.rew[i], self.next[i], self.done[i] = obs, act, rew, nxt, done
        self.ptr = (i + 1) % len(self.act)
        self.size = min(self.size + 1, len(self.act))

    def update(self, rng: np.random.Generator) -> float:
        a = self.args
        idx = rng.integers(0, self.size, size=a.batch)
        obs, nxt = torch.from_numpy(self.obs[idx]), torch.from_numpy(self.next[idx])
        with torch.no_grad():
            y = torch.from_numpy(self.rew[idx]) + a.gamma * (1 - torch.from_numpy(self.done[idx])) * \
                self.target(nxt).max(dim=1).values
        q = self.net(obs).gather(1, torch.from_numpy(self.act[idx]).unsqueeze(1)).squeeze(1)
        loss = nn.functional.smooth_l1_loss(q, y)
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        self.updates += 1
        if self.updates % a.target_sync == 0:
            self.target.load_state_dict(self.net.state_dict())
        return float(loss.detach())


def full_window(state: ShipmentState) -> Window:
    return 0, state.container.length, 0, state.container.width


@dataclass
class HierarchicalPolicy:
    """Served: (quadrant, sub-quadrant) pairs best Q first, up to `retries` pairs (module docstring)."""

    macro: nn.Module
    micro: nn.Module
    retries: int = 3
    name: str = "hierarchical"
    tally: Tally = field(default_factory=Tally)

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        c = target_container(state, box)
        if c is None:
            return None
        self.tally.decisions += 1
        whole = full_window(state)
        tries = 0
        for q in np.argsort(-q_values(self.macro, position_observation(state, c, box)), kind="stable"):
            win = quadrant(whole, int(q))
            for s in np.argsort(-q_values(self.micro, position_observation(state, c, box, window=win)), kind="stable"):
                p = cell_in(state, c, box, quadrant(win, int(s)))
                tries += 1
                self.tally.tries += 1
                if p is not None:
                    self.tally.feasible_tries += 1
                    self.tally.feasible_first += tries == 1
                    return p
                if tries >= self.retries:
                    self.tally.discarded += 1
                    return None
        self.tally.discarded += 1
        return None


def validate(macro: QNets, micro: QNets, args: Args, episodes: Sequence[Any]) -> dict[str, Any]:
    return served_validation(HierarchicalPolicy(macro.net, micro.net, args.retries), episodes)


def train(args: Args) -> Path:
    if args.reward not in ("seed", "fill"):
        raise ValueError(f"reward must be 'seed' or 'fill', got {args.reward!r}")
    check_training_seeds(args.base_seed, args.max_episodes, 0)
    rng = seed_everything(args.seed, args.threads)
    out = run_folder(args.out, f"hierarchical-{args.reward}")
    write_json(out / "args.json", dataclasses.asdict(args))
    warm_up()
    env = PositionEnv(args.dataset, args.base_seed, PositionRules("retry", args.retries), args.reward, args.penalty)
    macro, micro = QNets(args), QNets(args)
    val_eps = learner_validation(args.dataset, args.val_episodes)
    log, val_log = CsvLog(out / "log.csv"), CsvLog(out / "validation.csv")
    budget = Budget(args.minutes, args.steps)
    step, episode, best = 0, 0, -1.0

    def pick(nets: QNets, obs: np.ndarray, eps: float) -> int:
        return int(rng.integers(4)) if rng.random() < eps else int(np.argmax(q_values(nets.net, obs)))

    while not budget.over(step) and episode < args.max_episodes:
        env.reset(seed=args.seed + episode, options={"index": episode})
        done, ret, feasible, tries = False, 0.0, 0, 0
        pending: tuple[np.ndarray, int, np.ndarray, int, float] | None = None
        info: dict[str, Any] = {}
        while not done and not budget.over(step):
            state, box = env.state, env.box
            assert state is not None and box is not None
            eps = max(args.eps_end, args.eps_start - (args.eps_start - args.eps_end) * step / args.eps_steps)
            s_macro = position_observation(state, env.container, box)
            a_macro = pick(macro, s_macro, eps)
            win = quadrant(full_window(state), a_macro)
            s_micro = position_observation(state, env.container, box, window=win)
            a_micro = pick(micro, s_micro, eps)
            if pending is not None:  # the previous decision's next states are these
                pm, am, pn, an, r = pending
                macro.add(pm, am, r, s_macro, False)
                micro.add(pn, an, r, s_micro, False)
            p = cell_in(state, env.container, box, quadrant(win, a_micro))
            _, rew, done, _, info = env.step_cell(*(p_cell(state, box, p)))
            pending = (s_macro, a_macro, s_micro, a_micro, rew)
            ret, step, tries, feasible = ret + rew, step + 1, tries + 1, feasible + info["feasible"]
            if step >= args.warmup and step % args.train_every == 0:
                macro.update(rng)
                micro.update(rng)
            if step % args.eval_every == 0:
                row = {"step": step, "episode": episode, "seconds": round(budget.elapsed, 1),
                       **validate(macro, micro, args, val_eps)}
                val_log.write(row)
                print(row, flush=True)
                if row["val_fill"] > best:
                    best = row["val_fill"]
                    save(out / "best.pt", macro, micro, args)
        if pending is not None:
            pm, am, pn, an, r = pending
            macro.add(pm, am, r, pm, True)
            micro.add(pn, an, r, pn, True)
        log.write({"episode": episode, "step": step, "seconds": round(budget.elapsed, 1), "fill": info.get("fill"),
                   "containers": info.get("containers_used"), "unplaced": info.get("unplaced"),
                   "discarded": info.get("discarded"), "return": ret, "feasible_try_rate": feasible / max(tries, 1),
                   "eps": eps})
        episode += 1
    row = {"step": step, "episode": episode, "seconds": round(budget.elapsed, 1),
           **validate(macro, micro, args, val_eps)}
    val_log.write(row)
    if row["val_fill"] > best:
        best = row["val_fill"]
        save(out / "best.pt", macro, micro, args)
    save(out / "last.pt", macro, micro, args)
    log.close()
    val_log.close()
    curve_png(log.rows, "step", [("fill", "training episode fill"), ("feasible_try_rate", "feasible share of tries")],
              out / "learning_curve.png", f"hierarchical ({args.reward} reward)", "share")
    write_json(out / "summary.json", {"steps": step, "episodes": episode, "seconds": budget.elapsed,
                                      "best_val_fill": best, "last_validation": row})
    return out


def p_cell(state: ShipmentState, box: Box, p: Placement | None) -> tuple[int, int, int]:
    """The (fitting orientation, x, y) of a chosen placement for PositionEnv.step_cell; (-1, 0, 0) for none."""
    if p is None:
        return -1, 0, 0
    return fitting_index(state, box, (p.dx, p.dy, p.dz)), p.x, p.y


def save(path: Path, macro: QNets, micro: QNets, args: Args) -> None:
    torch.save({"macro": macro.net.state_dict(), "micro": micro.net.state_dict(), "args": dataclasses.asdict(args)},
               path)


def policy_from(path: Path, retries: int | None = None, name: str = "hierarchical") -> HierarchicalPolicy:
    blob = torch.load(path, weights_only=False)
    a = blob["args"]
    nets = []
    for key in ("macro", "micro"):
        net = mlp([POSITION_OBS, *a["hidden"], 4])
        net.load_state_dict(blob[key])
        net.eval()
        nets.append(net)
    return HierarchicalPolicy(nets[0], nets[1], retries or int(a["retries"]), name)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(Args, argv, "python -m training.learners.hierarchical", __doc__.split("\n\n")[0])
    print(f"wrote {train(args)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
