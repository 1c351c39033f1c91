"""SAC and DDPG placing the box at a continuous (i, j) with an orientation: the seed's "policy based methods".

    python -m training.learners.policy_gradient --algo sac              # default budget 30 min on this CPU
    python -m training.learners.policy_gradient --algo ddpg --minutes 5
    python -m training.learners.policy_gradient --algo sac --snap 5     # trained with the heuristic correction

State: the target container's top view max-pooled to 16 x 12 and the box's fitting orientations
(training.env.position_observation); action: [-1, 1]^3, (i, j) scaled to the anchors the orientation
allows and the orientation from the third coordinate (training.env.decode_position). The environment is
training.env.PositionEnv: the seed's handling of an infeasible cell ("ask again" under retry, up to
`retries` tries with the same state, then the box is discarded; or "discard" at once), the optional
heuristic correction (`snap`: the best-S feasible anchor within +-snap cells), and the step reward of
training.rewards (eq. 2) with `penalty` for an infeasible cell.

Algorithms (CleanRL's sac_continuous_action / ddpg_continuous_action, condensed): SAC with a
tanh-squashed Gaussian actor, twin Q-networks with Polyak-averaged targets and an automatically tuned
entropy weight (target entropy -3); DDPG with a deterministic tanh actor, Gaussian exploration noise
`noise`, one Q-network and Polyak targets. Each env try is a transition (an infeasible try leads to
the same state under "retry"). Validation: every `eval_every` steps the greedy actor (the mean action;
a retry asks the stochastic / noisy actor) plays `val_episodes` validation episodes as a served policy
(common.PositionPolicy) under the training rules; best.pt is the best validation fill.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from service.engine import warm_up
from training.env import POSITION_OBS, PositionEnv, PositionRules
from training.seeds import check_training_seeds

from .common import (
    Budget,
    CsvLog,
    PositionPolicy,
    Tally,
    curve_png,
    learner_validation,
    parse_args,
    run_folder,
    seed_everything,
    served_validation,
    write_json,
)

ALGOS = ("sac", "ddpg")
LOG_STD = (-5.0, 2.0)


@dataclass
class Args:
    algo: str = "sac"
    """"sac" or "ddpg"."""
    minutes: float = 30.0
    """Training wall-time budget; about 30 min is the documented default."""
    steps: int = 0
    """Stop after this many env steps instead (0: only the time budget)."""
    dataset: str = "cut"
    """Training dataset (training.seeds.TRAIN_DATASETS)."""
    base_seed: int = 30_000
    """Training episode i uses dataset seed base_seed + i."""
    max_episodes: int = 5_000
    """Training episodes at most (the seed range checked up front)."""
    infeasible: str = "retry"
    """The seed's handling of an infeasible cell: "retry" (ask again) or "discard"."""
    retries: int = 3
    """Tries per box under "retry"."""
    snap: int = 0
    """Heuristic correction radius in cells during training (0: off, the seed's plain agent)."""
    penalty: float = -0.02
    """Reward of an infeasible cell (about one cut box's share of a container's volume)."""
    hidden: tuple[int, ...] = (128, 128)
    """Hidden widths of the actor and critic MLPs."""
    lr: float = 3e-4
    """Adam learning rate (actor and critics)."""
    gamma: float = 0.99
    """Discount."""
    polyak: float = 0.005
    """Target-network averaging rate."""
    batch: int = 128
    """Minibatch size."""
    buffer: int = 100_000
    """Replay capacity (transitions)."""
    warmup: int = 2_000
    """Uniformly random actions before learning starts."""
    train_every: int = 2
    """Env steps per update."""
    noise: float = 0.2
    """DDPG exploration noise (std, action units)."""
    eval_every: int = 10_000
    """Env steps between validations."""
    val_episodes: int = 2
    """Validation episodes (training.seeds' validation seeds)."""
    seed: int = 0
    """Seed of python, numpy, torch and the env."""
    threads: int = 1
    """torch threads (the machine is shared)."""
    out: str = ""
    """Run folder (default runs/<algo>-<UTC time>)."""

    def rules(self) -> PositionRules:
        return PositionRules(self.infeasible, self.retries, self.snap)


def mlp(sizes: Sequence[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in itertools.pairwise(sizes):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers[:-1])


class Actor(nn.Module):
    """SAC: mean and log-std of a tanh-squashed Gaussian; DDPG: tanh(mean)."""

    def __init__(self, hidden: Sequence[int], stochastic: bool):
        super().__init__()
        self.body = mlp([POSITION_OBS, *hidden])
        self.stochastic = stochastic
        self.mean = nn.Linear(hidden[-1], 3)
        self.log_std = nn.Linear(hidden[-1], 3)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = torch.relu(self.body(obs))
        log_std = torch.tanh(self.log_std(h))
        lo, hi = LOG_STD
        return self.mean(h), lo + 0.5 * (hi - lo) * (log_std + 1)

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(action, log-prob) by the reparameterisation trick."""
        mean, log_std = self(obs)
        std = log_std.exp()
        u = mean + std * torch.randn_like(mean)
        a = torch.tanh(u)
        logp = (-0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * np.log(2 * np.pi)).sum(-1)
        logp = logp - torch.log(1 - a.pow(2) + 1e-6).sum(-1)
        return a, logp

    @torch.no_grad()
    def act(self, obs: np.ndarray, explore: bool, noise: float = 0.2) -> np.ndarray:
        o = torch.from_numpy(obs).unsqueeze(0)
        mean, _ = self(o)
        if not explore:
            out: np.ndarray = torch.tanh(mean)[0].numpy()
            return out
        if self.stochastic:
            sampled: np.ndarray = self.sample(o)[0][0].numpy()
            return sampled
        return np.clip(torch.tanh(mean)[0].numpy() + noise * np.random.standard_normal(3), -1, 1)


class Critic(nn.Module):
    def __init__(self, hidden: Sequence[int]):
        super().__init__()
        self.q = mlp([POSITION_OBS + 3, *hidden, 1])

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.q(torch.cat([obs, act], dim=-1)).squeeze(-1)
        return out


class Replay:
    def __init__(self, capacity: int):
        self.obs = np.zeros((capacity, POSITION_OBS), dtype=np.float32)
        self.next = np.zeros((capacity, POSITION_OBS), dtype=np.float32)
        self.act = np.zeros((capacity, 3), dtype=np.float32)
        self.rew = np.zeros(capacity, dtype=np.float32)
        self.done = np.zeros(capacity, dtype=np.float32)
        self.capacity, self.ptr, self.size = capacity, 0, 0

    def add(self, obs: np.ndarray, act: np.ndarray, rew: float, nxt: np.ndarray, done: bool) -> None:
        i = self.ptr
        self.obs[i], self.act[i], self.rew[i], self.next[i], self.done[i] = obs, act, rew, nxt, done
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def batch(self, rng: np.random.Generator, n: int) -> tuple[torch.Tensor, ...]:
        idx = rng.integers(0, self.size, size=n)
        return tuple(torch.from_numpy(a[idx]) for a in (self.obs, self.act, self.rew, self.next, self.done))


class Learner:
    """SAC or DDPG updates over a Replay."""

    def __init__(self, args: Args):
        self.args = args
        sac = args.algo == "sac"
        self.actor = Actor(args.hidden, stochastic=sac)
        self.actor_target = Actor(args.hidden, stochastic=sac)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critics = nn.ModuleList([Critic(args.hidden) for _ in range(2 if sac else 1)])
        self.targets = nn.ModuleList([Critic(args.hidden) for _ in range(2 if sac else 1)])
        self.targets.load_state_dict(self.critics.state_dict())
        self.q_opt = torch.optim.Adam(self.critics.parameters(), lr=args.lr)
        self.pi_opt = torch.optim.Adam(self.actor.parameters(), lr=args.lr)
        self.log_alpha = torch.zeros(1, requires_grad=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=args.lr)
        self.target_entropy = -3.0

    def update(self, obs: torch.Tensor, act: torch.Tensor, rew: torch.Tensor, nxt: torch.Tensor,
               done: torch.Tensor) -> dict[str, float]:
        a = self.args
        with torch.no_grad():
            if a.algo == "sac":
                next_a, next_logp = self.actor.sample(nxt)
                alpha = self.log_alpha.exp()
                q_next = torch.min(*[t(nxt, next_a) for t in self.targets]) - alpha * next_logp
            else:
                next_a = torch.tanh(self.actor_target(nxt)[0])
                q_next = self.targets[0](nxt, next_a)
            y = rew + a.gamma * (1 - done) * q_next
        q_loss = torch.stack([((c(obs, act) - y) ** 2).mean() for c in self.critics]).sum()
        self.q_opt.zero_grad()
        q_loss.backward()
        self.q_opt.step()
        if a.algo == "sac":
            pi_a, logp = self.actor.sample(obs)
            q_pi = torch.min(*[c(obs, pi_a) for c in self.critics])
            pi_loss = (self.log_alpha.exp().detach() * logp - q_pi).mean()
        else:
            pi_loss = -self.critics[0](obs, torch.tanh(self.actor(obs)[0])).mean()
        self.pi_opt.zero_grad()
        pi_loss.backward()
        self.pi_opt.step()
        if a.algo == "sac":
            alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
            self.alpha_opt.zero_grad()
            alpha_loss.backward()
            self.alpha_opt.step()
        else:
            self._polyak(self.actor, self.actor_target)
        self._polyak(self.critics, self.targets)
        return {"q_loss": float(q_loss.detach()), "pi_loss": float(pi_loss.detach()),
                "alpha": float(self.log_alpha.exp().detach())}

    def _polyak(self, src: nn.Module, dst: nn.Module) -> None:
        with torch.no_grad():
            for p, q in zip(src.parameters(), dst.parameters(), strict=True):
                q.mul_(1 - self.args.polyak).add_(self.args.polyak * p)


def served(actor: Actor, rules: PositionRules, noise: float, name: str) -> PositionPolicy:
    """The actor as a Policy: the mean action first, exploratory ones on a retry."""
    return PositionPolicy(lambda obs, explore: actor.act(obs, explore, noise), rules, name)


def validate(actor: Actor, args: Args, episodes: Sequence[Any]) -> dict[str, Any]:
    return served_validation(served(actor, args.rules(), args.noise, args.algo), episodes)


def train(args: Args) -> Path:
    if args.algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {args.algo!r}")
    check_training_seeds(args.base_seed, args.max_episodes, 0)
    rng = seed_everything(args.seed, args.threads)
    out = run_folder(args.out, f"{args.algo}{'-snap' if args.snap else ''}")
    write_json(out / "args.json", dataclasses.asdict(args))
    warm_up()
    env = PositionEnv(args.dataset, args.base_seed, args.rules(), "fill", args.penalty)
    learner = Learner(args)
    replay = Replay(args.buffer)
    val_eps = learner_validation(args.dataset, args.val_episodes)
    log, val_log = CsvLog(out / "log.csv"), CsvLog(out / "validation.csv")
    budget = Budget(args.minutes, args.steps)
    step, episode, best = 0, 0, -1.0
    stats: dict[str, float | None] = {"q_loss": None, "pi_loss": None, "alpha": None}
    while not budget.over(step) and episode < args.max_episodes:
        obs, info = env.reset(seed=args.seed + episode, options={"index": episode})
        done, ret, tally = False, 0.0, Tally()
        while not done and not budget.over(step):
            if step < args.warmup:
                act = rng.uniform(-1, 1, 3).astype(np.float32)
            else:
                act = learner.actor.act(obs, True, args.noise).astype(np.float32)
            nxt, rew, done, _, info = env.step(act)
            replay.add(obs, act, rew, nxt, done)
            obs, ret, step = nxt, ret + rew, step + 1
            tally.tries += 1
            tally.feasible_tries += info["feasible"]
            tally.snapped += info["snapped"]
            if step >= args.warmup and replay.size >= args.batch and step % args.train_every == 0:
                stats.update(learner.update(*replay.batch(rng, args.batch)))
            if step % args.eval_every == 0:
                row = {"step": step, "episode": episode, "seconds": round(budget.elapsed, 1),
                       **validate(learner.actor, args, val_eps)}
                val_log.write(row)
                print(row, flush=True)
                if row["val_fill"] > best:
                    best = row["val_fill"]
                    save(out / "best.pt", learner.actor, args)
        log.write({"episode": episode, "step": step, "seconds": round(budget.elapsed, 1), "fill": info["fill"],
                   "containers": info["containers_used"], "placed": info["placed"], "unplaced": info["unplaced"],
                   "discarded": info["discarded"], "return": ret,
                   "feasible_try_rate": tally.feasible_tries / max(tally.tries, 1),
                   "snapped_per_try": tally.snapped / max(tally.tries, 1), **stats})
        episode += 1
    row = {"step": step, "episode": episode, "seconds": round(budget.elapsed, 1),
           **validate(learner.actor, args, val_eps)}
    val_log.write(row)
    if row["val_fill"] > best:
        best = row["val_fill"]
        save(out / "best.pt", learner.actor, args)
    save(out / "last.pt", learner.actor, args)
    log.close()
    val_log.close()
    curve_png(log.rows, "step", [("fill", "training episode fill"), ("feasible_try_rate", "feasible share of tries")],
              out / "learning_curve.png", f"{args.algo} (snap {args.snap}, {args.infeasible})", "share")
    write_json(out / "summary.json", {"steps": step, "episodes": episode, "seconds": budget.elapsed,
                                      "best_val_fill": best, "last_validation": row})
    return out


def save(path: Path, actor: Actor, args: Args) -> None:
    torch.save({"state_dict": actor.state_dict(), "args": dataclasses.asdict(args)}, path)


def load(path: Path) -> tuple[Actor, dict[str, Any]]:
    blob = torch.load(path, weights_only=False)
    a = blob["args"]
    actor = Actor(tuple(a["hidden"]), stochastic=a["algo"] == "sac")
    actor.load_state_dict(blob["state_dict"])
    actor.eval()
    return actor, a


def policy_from(path: Path, rules: PositionRules, name: str) -> PositionPolicy:
    actor, a = load(path)
    return served(actor, rules, float(a["noise"]), name)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(Args, argv, "python -m training.learners.policy_gradient", __doc__.split("\n\n")[0])
    print(f"wrote {train(args)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
