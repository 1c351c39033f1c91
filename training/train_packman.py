"""Train PackMan's Q-network (the seed's Algorithm 0): behavioural cloning of an expert, then DQN.

    python -m training.train_packman --out runs/packman-v2        # the default recipe: ~35 min on 2 loaded cores
    python -m training.train_packman --dataset cut --candidates walle_seed --features v1 --teacher tallest \
        --out runs/packman-max                                    # the recipe of the v1 models

Writes into --out: log.csv (one row per episode), validation.csv, learning_curve.png,
checkpoints/last.pt and checkpoints/best.pt (the best validation score), args.json, summary.json.
`train()` reads top to bottom in named steps: seed, open the run folder, warm start, then per episode
play-and-learn, log, and every `eval_every` episodes validate, checkpoint and plot; last the summary.

Algorithm 0, with the choices the seed leaves open:

- Per step: the candidate policy's top-K (`candidates`: "feature_score", the default heuristic, or
  "walle_seed", the seed's WallE of the v1 models), their feature rows (service.policies.features,
  feature set `features`: "v2" adds feature_score's own terms and score to "v1", "v3" the seed's
  past four frames, as the last four placements, to "v2"), eps-greedy over
  the valid candidates (a uniformly random one with probability eps, else argmax Q).
- Episodes: `dataset` "mix" (training.mix: cut at four container sizes, RS in its three settings,
  parcels, BR-like, each with its support rule), or one dataset ("cut", "rs") as the v1 models.
- Rewards: eq. 2 per step, eq. 3 at the end propagated back with rho (training.rewards, whose
  RewardWeights holds the weights' defaults); because the terminal reward is known only at the end,
  an episode's transitions enter the replay buffer when it ends. tau is the running mean fill of the
  past training episodes.
- Replay buffer: a ring of `buffer_steps` steps, each storing all K candidate rows (float16, the
  views are heights / H so 3 significant digits are plenty), the action, the reward and whether it
  ended the episode; a step's next state is the following slot, so no state is stored twice.
- Update every `train_every` env steps once `warmup_steps` are stored: a minibatch of `batch`
  transitions, y = r + gamma * max_a' Q_target(s', a') over the valid next candidates (y = r at
  the terminal step), loss = mean (y - Q(s, a))^2, Adam; the target network is copied every
  `target_sync` updates.
- Warm start (the seed's behavioural cloning, as "Deep Q-learning from Demonstrations"): with a
  teacher, `demo_episodes` teacher-played episodes (training.seeds' demonstration seeds, disjoint from
  the training and validation seeds; their terminal reward uses tau_init) fill a demonstration
  buffer; `pretrain_updates` updates use it alone (the BC phase), with the TD loss plus the cloning
  loss `bc_loss`: "margin", the large-margin loss max_a [Q(s,a) + margin * (a != a_teacher)] -
  Q(s, a_teacher), or "ce", the cross-entropy of softmax(Q / margin) over the valid candidates
  against the teacher's index; afterwards every update adds `demo_weight` times that loss on a
  demonstration minibatch to the agent's TD loss, so the agent starts from the teacher's ranking
  and TD learning may move away where returns say so. The network after the BC phase is validated
  (validation.csv's episode -1) and kept as checkpoints/bc.pt (the ablation's "BC only"; best.pt
  may be it); `episodes` 0 stops there. Teachers: "expert" (training.expert: the candidate whose roll-out over the
  episode's next `expert_horizon` boxes ends best, among the first `expert_k`; it knows the future,
  which is fine for training data), "tallest" (the candidate with the largest dz, the v1 models').
- eps decays linearly from eps_start to eps_end over the first `eps_decay` fraction of episodes.
- Validation (model selection, never the evaluation set): every `eval_every` episodes the greedy
  policy runs `val_episodes` validation episodes (training.seeds / training.mix, whose ranges
  `validate` enforces); best.pt is the checkpoint with the lowest mean containers used, ties broken
  by higher fill; on "mix", whose kinds use one container or several, the highest mean fill (fill
  counts the containers used too: the same boxes in fewer containers fill them more).
- The learning curve (training.plots) shows each episode's fill (and a rolling mean), tau, and the
  candidate policy's own fill on the same episode (run on every training episode for that; it is
  cheap next to the episode itself).
- summary.json records the code revision the run started from (training.revision: HEAD, "+dirty"
  when the model code has uncommitted changes, with those paths), so the exported manifest names the
  code that trained the model, not the code that exported it.
- Seeding: one block (python, numpy, torch, the env) from `seed`; the dataset seeds are separate
  (`base_seed`). Device "auto" (default): CUDA when present, else the CPU.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import random
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch

from service.engine import InvalidInput, ShipmentState, Support, warm_up
from service.policies import features
from service.policies.packman import CANDIDATE_POLICIES, candidate_policy

from . import plots
from .calibrate import THRESHOLDS
from .datasets import Episode
from .env import PackingEnv
from .expert import DEFAULT_EXPERT_K, DEFAULT_HORIZON, Expert
from .mix import demonstration_mix, mix_episode, validation_mix
from .qnet import NETS, QNetwork, make_qnet
from .revision import code_revision, dirty_model_paths
from .rewards import RewardWeights, RunningMean, propagate_terminal
from .seeds import TRAIN_SEED_MIN, check_training_seeds, demonstration_episodes, validation_episodes

TEACHERS = ("none", "tallest", "expert")
BC_LOSSES = ("margin", "ce")
REWARD = RewardWeights()
"""The reward weights' defaults, declared in training.rewards and offered as the --beta1..4 / --rho flags."""


@dataclass
class Args:
    episodes: int = 300
    """DQN episodes after the BC phase (0: BC only)."""
    reduction: str = "max"
    """State reduction: "max" (max-pooling) or "aggregate" ((mean-min)/(max-min))."""
    k: int = features.DEFAULT_K
    """Candidates per decision (the candidate policy's top-K)."""
    dataset: str = "mix"
    """Training episodes: "mix" (training.mix) or one of training.seeds.TRAIN_DATASETS."""
    candidates: str = "feature_score"
    """Candidate policy (service.policies.packman.CANDIDATE_POLICIES)."""
    features: str = "v2"
    """Feature set of the rows (service.policies.features.FEATURE_SETS)."""
    base_seed: int = TRAIN_SEED_MIN
    """Training episode i uses dataset seed base_seed + i (>= 1000: never an evaluation seed)."""
    seed: int = 0
    """Seed of python, numpy, torch and the env (network init, exploration, minibatches)."""
    net: str = "mlp"
    """Q-network (training.qnet.NETS): "mlp" over the whole row, or "cnn" over the two views with the
    extras batch-normed and joined late."""
    hidden: tuple[int, ...] = (256, 64)
    """Hidden layer widths: the MLP's; for the cnn, the views' embedding and then the head's."""
    gamma: float = 0.99
    """TD discount."""
    lr: float = 3e-4
    """Adam learning rate."""
    batch: int = 64
    """Minibatch size (transitions)."""
    buffer_steps: int = 20_000
    """Replay buffer capacity in steps (~42 cut episodes; ~32 KB each at K=10)."""
    warmup_steps: int = 2_000
    """Stored steps before the first update."""
    train_every: int = 4
    """Env steps between updates."""
    target_sync: int = 250
    """Updates between target-network copies."""
    eps_start: float = 0.2
    """Initial exploration probability."""
    eps_end: float = 0.02
    """Final exploration probability."""
    eps_decay: float = 0.6
    """Fraction of the episodes over which eps decays linearly."""
    tau_init: float = 0.7
    """tau before the first episode ends (about WallE's fill on cut)."""
    beta1: float = REWARD.beta1
    beta2: float = REWARD.beta2
    beta3: float = REWARD.beta3
    beta4: float = REWARD.beta4
    rho: float = REWARD.rho
    """beta1..beta4 and rho: the reward weights, as training.rewards.RewardWeights describes them."""
    teacher: str = "expert"
    """Demonstrations for the warm start: "expert" (training.expert), "tallest" (largest dz) or "none"."""
    expert_k: int = DEFAULT_EXPERT_K
    """Candidates the expert rolls out."""
    expert_horizon: int = DEFAULT_HORIZON
    """Upcoming boxes each expert roll-out places."""
    bc_loss: str = "margin"
    """Cloning loss: "margin" (DQfD large margin) or "ce" (cross-entropy over the top-K)."""
    demo_episodes: int = 45
    """Teacher episodes stored as demonstrations (training.seeds' demonstration seeds)."""
    pretrain_updates: int = 6_000
    """Updates on the demonstrations alone before the first agent episode."""
    demo_cache: str = ""
    """An .npz of the demonstrations: loaded when it exists (made with the same DEMO_KEYS args, or with a
    feature set that extends this one, features.extends), else written once collected; "" keeps them in
    memory only."""
    demo_batch: int = 32
    """Demonstration transitions per update (pretraining and, while training, beside each agent minibatch)."""
    margin: float = 0.02
    """Large-margin loss: Q of a non-teacher candidate must stay `margin` below the teacher's."""
    demo_weight: float = 1.0
    """Weight of the demonstration loss (TD + margin) beside the agent's TD loss after pretraining."""
    eval_every: int = 50
    """Episodes between validation runs (and checkpoints)."""
    val_episodes: int = 18
    """Validation episodes per run."""
    min_advantages: tuple[float, ...] = THRESHOLDS
    """Thresholds tried on the validation episodes after training (features.pick): best.pt and bc.pt
    keep the best one as "min_advantage", which export writes into the manifest."""
    device: str = "auto"
    """"auto" (CUDA when present, else CPU), "cpu" or "cuda"."""
    threads: int = 1
    """torch intra-op threads (the machine is shared)."""
    out: str = ""
    """Output folder (default runs/packman-<features>-<UTC time>)."""
    progress: bool = True
    """Show a tqdm progress bar."""

    def weights(self) -> RewardWeights:
        return RewardWeights(**{f.name: getattr(self, f.name) for f in dataclasses.fields(RewardWeights)})

    def epsilon(self, index: int) -> float:
        """Exploration probability of training episode `index`."""
        return self.eps_end + (self.eps_start - self.eps_end) * max(
            0.0, 1 - index / max(1, self.eps_decay * self.episodes)
        )


def parse_args(argv: list[str] | None = None) -> Args:
    parser = argparse.ArgumentParser(prog="python -m training.train_packman", description=__doc__.split("\n\n")[0])
    for f in dataclasses.fields(Args):
        default = f.default
        flag = "--" + f.name.replace("_", "-")
        if isinstance(default, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default)
        elif isinstance(default, tuple):
            kind = type(default[0]) if default else int
            parser.add_argument(flag, type=kind, nargs="*", default=list(default))
        else:
            parser.add_argument(flag, type=type(default), default=default)
    ns = parser.parse_args(argv)
    values = vars(ns)
    values["hidden"] = tuple(values["hidden"])
    values["min_advantages"] = tuple(values["min_advantages"])
    args = Args(**values)
    validate(args)
    return args


def validate(args: Args) -> None:
    features.check_reduction(args.reduction)
    features.check_feature_set(args.features)
    if args.episodes < 0 or args.k < 1 or args.batch < 1 or args.buffer_steps < args.batch:
        raise ValueError("episodes must be >= 0, k and batch >= 1 and buffer_steps >= batch")
    check_training_seeds(args.base_seed, args.episodes, args.demo_episodes)
    if args.teacher not in TEACHERS:
        raise ValueError(f"teacher must be one of {TEACHERS}, got {args.teacher!r}")
    if args.candidates not in CANDIDATE_POLICIES:
        raise ValueError(f"candidates must be one of {tuple(CANDIDATE_POLICIES)}, got {args.candidates!r}")
    if args.net not in NETS:
        raise ValueError(f"net must be one of {NETS}, got {args.net!r}")
    if args.bc_loss not in BC_LOSSES:
        raise ValueError(f"bc_loss must be one of {BC_LOSSES}, got {args.bc_loss!r}")
    if args.episodes == 0 and args.teacher == "none":
        raise ValueError("episodes 0 (BC only) needs a teacher")


# -- replay buffer ------------------------------------------------------------------------------------


class Replay:
    """Ring of steps; slot i's next state is slot i + 1 unless slot i ended its episode."""

    def __init__(self, capacity: int, k: int, n_features: int):
        self.capacity = capacity
        self.feats = np.zeros((capacity, k, n_features), dtype=np.float16)
        self.n_valid = np.zeros(capacity, dtype=np.int16)
        self.action = np.zeros(capacity, dtype=np.int64)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.done = np.zeros(capacity, dtype=bool)
        self.ptr = 0
        self.size = 0

    def push_episode(self, feats: list[np.ndarray], actions: list[int], rewards: np.ndarray) -> None:
        """One whole episode (whose last step is terminal), in order."""
        n = len(actions)
        for t in range(n):
            i = self.ptr
            rows = feats[t]
            self.feats[i] = 0
            self.feats[i, : rows.shape[0]] = rows
            self.n_valid[i] = rows.shape[0]
            self.action[i] = actions[t]
            self.reward[i] = rewards[t]
            self.done[i] = t == n - 1
            self.ptr = (i + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)

    def sample(self, rng: np.random.Generator, batch: int) -> np.ndarray:
        # the newest slot is always terminal, so every non-terminal slot's successor is valid
        return rng.integers(0, self.size, size=batch)


# -- the trainer --------------------------------------------------------------------------------------


@dataclass
class Trainer:
    args: Args
    device: torch.device
    net: QNetwork = field(init=False)
    target: QNetwork = field(init=False)

    def __post_init__(self) -> None:
        a = self.args
        self.n_features = features.n_features(a.features)
        self.net = make_qnet(a.net, self.n_features, a.hidden).to(self.device)
        self.target = make_qnet(a.net, self.n_features, a.hidden).to(self.device)
        self.target.load_state_dict(self.net.state_dict())
        self.target.eval()  # it only ever computes targets (the cnn's batch norm: running statistics)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=a.lr)
        self.replay = Replay(a.buffer_steps if a.episodes else a.batch, a.k, self.n_features)
        self.rng = np.random.default_rng(a.seed)
        self.updates = 0
        self.steps = 0
        """Env steps the agent has taken (updates happen every `train_every` of them)."""
        self.losses: list[float] = []

    @torch.no_grad()
    def q(self, rows: np.ndarray) -> np.ndarray:
        self.net.eval()  # acting sees one decision's rows: the cnn's batch norm must not use their statistics
        try:
            out: np.ndarray = self.net(torch.from_numpy(rows).to(self.device)).cpu().numpy()
        finally:
            self.net.train()
        return out

    def act(self, rows: np.ndarray, eps: float) -> int:
        n = rows.shape[0]
        if n == 1:
            return 0
        if self.rng.random() < eps:
            return int(self.rng.integers(0, n))
        return int(np.argmax(self.q(rows)))

    def _loss(self, r: Replay, batch: int, with_margin: bool) -> torch.Tensor:
        """Mean squared TD error on a minibatch of r; with_margin adds the large-margin loss (demonstrations)."""
        a = self.args
        dev = self.device
        idx = r.sample(self.rng, batch)
        nxt = (idx + 1) % r.capacity
        actions = torch.from_numpy(r.action[idx]).to(dev)
        k_index = torch.arange(a.k, device=dev)[None, :]
        if with_margin:
            q_all = self.net(torch.from_numpy(r.feats[idx].astype(np.float32)).to(dev))  # (B, K)
            q = q_all.gather(1, actions[:, None]).squeeze(1)
        else:
            q = self.net(torch.from_numpy(r.feats[idx, r.action[idx]].astype(np.float32)).to(dev))
        with torch.no_grad():
            q_next = self.target(torch.from_numpy(r.feats[nxt].astype(np.float32)).to(dev))  # (B, K)
            valid_next = k_index < torch.from_numpy(r.n_valid[nxt].astype(np.int64)).to(dev)[:, None]
            q_next = torch.where(valid_next, q_next, torch.full_like(q_next, -1e9)).max(dim=1).values
            not_done = torch.from_numpy(~r.done[idx]).to(dev).float()
            y = torch.from_numpy(r.reward[idx]).to(dev) + a.gamma * not_done * q_next
        loss = torch.mean((y - q) ** 2)
        if with_margin:
            valid = k_index < torch.from_numpy(r.n_valid[idx].astype(np.int64)).to(dev)[:, None]
            if a.bc_loss == "ce":
                logits = torch.where(valid, q_all / a.margin, torch.full_like(q_all, -1e9))
                loss = loss + torch.nn.functional.cross_entropy(logits, actions)
            else:
                bonus = torch.where(k_index == actions[:, None], 0.0, a.margin)
                upper = torch.where(valid, q_all + bonus, torch.full_like(q_all, -1e9)).max(dim=1).values
                loss = loss + torch.mean(upper - q)
        return loss

    def update(self, demo: Replay | None, agent: bool = True) -> float:
        """One gradient step: TD on the agent's buffer (when `agent`), plus TD + margin on the demonstrations."""
        a = self.args
        loss = torch.zeros((), device=self.device)
        if agent:
            loss = loss + self._loss(self.replay, a.batch, with_margin=False)
        if demo is not None and demo.size:
            loss = loss + (a.demo_weight if agent else 1.0) * self._loss(demo, a.demo_batch, with_margin=True)
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        self.updates += 1
        if self.updates % a.target_sync == 0:
            self.target.load_state_dict(self.net.state_dict())
        return float(loss.item())

    def checkpoint(self, path: Path, episode: int, extra: dict[str, Any]) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(
            {
                "net": self.net.state_dict(),
                "optimizer": self.optimizer.state_dict(),
                "episode": episode,
                "args": dataclasses.asdict(self.args),
                "n_features": self.n_features,
                **extra,
            },
            path,
        )


def greedy_episode(
    trainer: Trainer,
    env: PackingEnv,
    episode: Episode,
    support: Support | None = None,
    min_advantage: float = 0.0,
    min_advantage_fixed_up: float | None = None,
) -> ShipmentState:
    """The network's greedy play of `episode`, as served: features.pick at the threshold of each box
    (features.threshold_for)."""
    # `is None`, not `or`: Support is an IntEnum and Support.NONE is 0, so `support or env.support` played
    # every support-"none" validation episode under the env's rule (corners)
    obs, _ = env.reset(options={"episode": episode, "support": env.support if support is None else support})
    done = False
    while not done:
        n = int(obs["mask"].sum())
        threshold = features.threshold_for(env.box, min_advantage, min_advantage_fixed_up)
        action = features.pick(trainer.q(env.features), threshold) if n > 1 else 0
        obs, _, done, _, _ = env.step(action)
    assert env.state is not None
    return env.state


def teacher_action(candidates: list[Any]) -> int:
    """The "tallest" teacher: the candidate with the largest dz, ties to the better rank."""
    return max(range(len(candidates)), key=lambda i: (candidates[i].dz, -i))


def episodes_with_support(
    dataset: str, count: int, purpose: str, support: Support
) -> list[tuple[Episode, Support]]:
    """The demonstration or validation episodes of a run and the support rule of each."""
    if dataset == "mix":
        items = demonstration_mix(count) if purpose == "demo" else validation_mix(count)
        return [mix_episode(item) for item in items]
    eps = demonstration_episodes(dataset, count) if purpose == "demo" else validation_episodes(dataset, count)
    return [(e, support) for e in eps]


DEMO_KEYS = (
    "dataset", "candidates", "features", "reduction", "k", "teacher", "expert_k", "expert_horizon", "demo_episodes",
    "tau_init", "beta1", "beta2", "beta3", "beta4", "rho",
)
"""The args that make a set of demonstrations (the cache is valid only for the same values)."""


def demonstrations(args: Args, env: PackingEnv) -> tuple[Replay | None, dict[str, float]]:
    """Teacher episodes on the demonstration seeds, stored like agent episodes (tau = tau_init);
    loaded from / saved to `demo_cache` when it is set."""
    if args.teacher == "none" or args.demo_episodes == 0:
        return None, {}
    made_by = {key: getattr(args, key) for key in DEMO_KEYS}
    cache = Path(args.demo_cache) if args.demo_cache else None
    if cache is not None and cache.exists():
        with np.load(cache) as data:
            saved = json.loads(str(data["made_by"]))
            # a cache of wider rows whose first columns are this feature set's rows (v3 extends v2) serves
            # it too: the same decisions, learnt with fewer features (the ablation of a feature set)
            prefix = features.extends(saved.get("features", ""), args.features)
            if {**saved, "features": args.features} != made_by or not prefix:
                raise ValueError(f"demo cache {cache} was made with {saved}, this run asks for {made_by}")
            width = features.n_features(args.features)
            demo = Replay(int(data["action"].shape[0]), args.k, width)
            demo.feats[:] = data["feats"][:, :, :width]
            for name in ("n_valid", "action", "reward", "done"):
                getattr(demo, name)[:] = data[name]
            demo.size = demo.capacity
            return demo, json.loads(str(data["info"]))
    demo, info = collect_demonstrations(args, env)
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        with cache.open("wb") as f:
            np.savez(
                f, feats=demo.feats, n_valid=demo.n_valid, action=demo.action, reward=demo.reward, done=demo.done,
                made_by=json.dumps(made_by), info=json.dumps(info),
            )
    return demo, info


def collect_demonstrations(args: Args, env: PackingEnv) -> tuple[Replay, dict[str, float]]:
    """The teacher plays the demonstration episodes (a progress bar with --progress)."""
    runs: list[tuple[list[np.ndarray], list[int], np.ndarray]] = []
    fills, used = [], []
    env.tau = args.tau_init
    expert = Expert(candidate_policy(args.candidates), args.expert_k, args.expert_horizon)
    items = episodes_with_support(args.dataset, args.demo_episodes, "demo", env.support)
    if args.progress:
        from tqdm import tqdm

        items = tqdm(items, unit="demonstration")
    for ep, support in items:
        _, info = env.reset(options={"episode": ep, "support": support})
        feats: list[np.ndarray] = []
        actions: list[int] = []
        rewards: list[float] = []
        done = False
        while not done:
            if env.features.shape[0] == 0:
                _, _, done, _, info = env.step(0)
                break
            if args.teacher == "expert":
                assert env.state is not None
                action = expert.choose_index(env.state, env.candidates, env.upcoming, ep.stop_at_first_unplaced)
            else:
                action = teacher_action(env.candidates)
            feats.append(env.features.astype(np.float16))
            actions.append(action)
            _, reward, done, _, info = env.step(action)
            rewards.append(reward)
        if actions:
            runs.append(
                (feats, actions, propagate_terminal(np.array(rewards), float(info["terminal_reward"]), args.rho))
            )
        fills.append(float(info["fill"]))
        used.append(float(info["containers_used"]))
    demo = Replay(sum(len(r[1]) for r in runs), args.k, features.n_features(args.features))
    for run in runs:
        demo.push_episode(*run)
    chosen = demo.action[: demo.size]
    return demo, {
        "teacher_fill": float(np.mean(fills)),
        "teacher_containers_used": float(np.mean(used)),
        "demo_steps": float(demo.size),
        "teacher_rank0_share": float(np.mean(chosen == 0)) if demo.size else 0.0,
    }


@torch.no_grad()
def agreement(trainer: Trainer, demo: Replay) -> float:
    """Share of the demonstration steps whose argmax Q is the teacher's candidate (training accuracy)."""
    hits = 0
    for start in range(0, demo.size, 1024):
        rows = demo.feats[start : start + 1024].astype(np.float32)
        q = torch.from_numpy(trainer.q(rows.reshape(-1, rows.shape[-1])).reshape(rows.shape[:2]))
        valid = torch.arange(demo.feats.shape[1], device=q.device)[None, :] < torch.from_numpy(
            demo.n_valid[start : start + 1024].astype(np.int64)
        ).to(q.device)[:, None]
        best = torch.where(valid, q, torch.full_like(q, -1e9)).argmax(dim=1).cpu().numpy()
        hits += int((best == demo.action[start : start + 1024]).sum())
    return hits / max(1, demo.size)


def heuristic_episode(candidates: str, episode: Episode, support: Support = Support.CORNERS) -> ShipmentState:
    """The candidate policy's own greedy play of an episode (the env's protocol: a box that fits
    nowhere is skipped, or ends an episode with stop_at_first_unplaced)."""
    state = ShipmentState(episode.container, episode.max_containers, support)
    policy = candidate_policy(candidates)
    for box in episode.boxes:
        try:
            p = policy.choose(state, box)
        except InvalidInput:
            p = None
        if p is not None:
            state.place(p, box)
        elif episode.stop_at_first_unplaced:
            break
    return state


# -- the steps of a run -------------------------------------------------------------------------------


def seed_everything(args: Args) -> torch.device:
    """The one seeding block (python, numpy, torch), torch's threads, and the device."""
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    if args.device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(args.device)


def open_run(args: Args) -> Path:
    """The output folder, created, with args.json in it."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    out = Path(args.out or f"runs/packman-{args.features}-{stamp}")
    out.mkdir(parents=True, exist_ok=True)
    (out / "args.json").write_text(json.dumps(dataclasses.asdict(args), indent=1))
    return out


def pretrain(trainer: Trainer, demo: Replay | None, updates: int) -> None:
    """Updates on the demonstrations alone (none without a teacher)."""
    for _ in range(updates if demo is not None else 0):
        trainer.update(demo, agent=False)


def play_and_learn(
    trainer: Trainer, env: PackingEnv, index: int, eps: float, tau: RunningMean, demo: Replay | None
) -> dict[str, Any]:
    """Training episode `index`: eps-greedy play with updates as it goes, the episode into the replay
    buffer once its terminal reward is known, the heuristic on the same episode, tau updated. Its log row."""
    args = trainer.args
    t0 = time.perf_counter()
    env.tau = tau.value
    _, info = env.reset(options={"index": index})
    feats: list[np.ndarray] = []
    actions: list[int] = []
    rewards: list[float] = []
    losses: list[float] = []
    done = False
    while not done:
        rows_now = env.features
        if rows_now.shape[0] == 0:  # degenerate episode: nothing placeable
            _, _, done, _, info = env.step(0)
            break
        action = trainer.act(rows_now, eps)
        feats.append(rows_now.astype(np.float16))
        actions.append(action)
        _, reward, done, _, info = env.step(action)
        rewards.append(reward)
        trainer.steps += 1
        if trainer.replay.size >= args.warmup_steps and trainer.steps % args.train_every == 0:
            losses.append(trainer.update(demo))
    zeta = float(info["terminal_reward"])
    if actions:
        trainer.replay.push_episode(feats, actions, propagate_terminal(np.array(rewards), zeta, args.rho))
    base = heuristic_episode(args.candidates, env.episode, env.episode_support) if env.episode is not None else None
    row = {
        "episode": index,
        "steps": len(actions),
        "fill": info["fill"],
        "containers_used": info["containers_used"],
        "unplaced": info["unplaced"],
        "heuristic_fill": base.fill if base else 0.0,
        "heuristic_containers": base.containers_used if base else 0,
        "tau": tau.value,
        "zeta": zeta,
        "epsilon": eps,
        "return": float(np.sum(rewards)),
        "loss": float(np.mean(losses)) if losses else "",
        "updates": trainer.updates,
        "seconds": time.perf_counter() - t0,
    }
    tau.add(float(info["fill"]))
    return row


class Validation:
    """The greedy policy on the validation episodes, against the candidate policy's once-computed
    result there; each run writes last.pt, best.pt when it is the best so far, and validation.csv."""

    def __init__(self, args: Args, out: Path, support: Support):
        self.out = out
        self.by_fill = args.dataset == "mix"
        self.episodes = episodes_with_support(args.dataset, args.val_episodes, "validation", support)
        base = [heuristic_episode(args.candidates, e, s) for e, s in self.episodes]
        self.heuristic_fill = float(np.mean([s.fill for s in base]))
        self.heuristic_used = float(np.mean([s.containers_used for s in base]))
        self.heuristic_fills = " ".join(f"{s.fill:.4f}" for s in base)
        self.rows: list[dict[str, Any]] = []
        self._best: tuple[float, float] | None = None

    def key(self, used: float, fill: float) -> tuple[float, float]:
        """Lower is better: (containers, -fill), or on "mix" (-fill, containers)."""
        return (-fill, used) if self.by_fill else (used, -fill)

    def run(self, trainer: Trainer, env: PackingEnv, index: int, tau: float) -> None:
        states = [greedy_episode(trainer, env, e, s) for e, s in self.episodes]
        used = float(np.mean([s.containers_used for s in states]))
        fill = float(np.mean([s.fill for s in states]))
        self.rows.append(
            {
                "episode": index,
                "containers_used": used,
                "fill": fill,
                "heuristic_containers_used": self.heuristic_used,
                "heuristic_fill": self.heuristic_fill,
                "fills": " ".join(f"{s.fill:.4f}" for s in states),
                "heuristic_fills": self.heuristic_fills,
            }
        )
        extra = {"validation": self.rows[-1], "tau": tau}
        trainer.checkpoint(self.out / "checkpoints" / "last.pt", index, extra)
        if self._best is None or self.key(used, fill) < self._best:
            self._best = self.key(used, fill)
            trainer.checkpoint(self.out / "checkpoints" / "best.pt", index, extra)
        with (self.out / "validation.csv").open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(self.rows[0]))
            w.writeheader()
            w.writerows(self.rows)

    def best(self) -> dict[str, Any] | None:
        return min(self.rows, key=lambda v: self.key(v["containers_used"], v["fill"])) if self.rows else None


def choose_min_advantage(
    trainer: Trainer, env: PackingEnv, validation: Validation, checkpoint: Path
) -> list[dict[str, Any]]:
    """Load `checkpoint`, play the validation episodes at each of `min_advantages` and store the best
    threshold (validation.key; ties to the smaller) in the checkpoint as "min_advantage". Then, where
    some validation episodes hold boxes that keep one side up, the same sweep for those boxes alone
    (the others at the threshold just chosen) over those episodes, stored as "min_advantage_fixed_up"
    (training/calibrate.py does the same for an exported model). The rows of both sweeps."""
    ckpt = torch.load(checkpoint, map_location=trainer.device, weights_only=False)
    trainer.net.load_state_dict(ckpt["net"])

    def sweep(items: list[tuple[Episode, Support]], fixed_up: bool) -> list[dict[str, Any]]:
        rows = []
        for threshold in trainer.args.min_advantages:
            general, own = (ckpt["min_advantage"], threshold) if fixed_up else (threshold, None)
            states = [greedy_episode(trainer, env, e, s, general, own) for e, s in items]
            used = float(np.mean([s.containers_used for s in states]))
            fill = float(np.mean([s.fill for s in states]))
            rows.append({"min_advantage": threshold, "containers_used": used, "fill": fill})
        return rows

    def best(rows: list[dict[str, Any]]) -> float:
        key = min(rows, key=lambda r: (validation.key(r["containers_used"], r["fill"]), r["min_advantage"]))
        return float(key["min_advantage"])

    rows = sweep(validation.episodes, False)
    ckpt["min_advantage"] = best(rows)
    ckpt["min_advantage_sweep"] = rows
    upright = [(e, s) for e, s in validation.episodes if any(features.keeps_up(b) for b in e.boxes)]
    if upright:
        up_rows = sweep(upright, True)
        ckpt["min_advantage_fixed_up"] = best(up_rows)
        ckpt["min_advantage_fixed_up_sweep"] = up_rows
        rows = rows + [{**r, "fixed_up": True} for r in up_rows]
    torch.save(ckpt, checkpoint)
    return rows


class EpisodeLog:
    """log.csv, one row per training episode, flushed as it goes; the rows are kept for the plot."""

    def __init__(self, path: Path):
        self._file = path.open("w", newline="")
        self._writer: csv.DictWriter[str] | None = None
        self.rows: list[dict[str, Any]] = []

    def write(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        if self._writer is None:
            self._writer = csv.DictWriter(self._file, fieldnames=list(row))
            self._writer.writeheader()
        self._writer.writerow(row)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


@contextmanager
def progress_bar(args: Args) -> Iterator[Any]:
    """A tqdm bar over the episodes, or None without --progress."""
    if not args.progress:
        yield None
        return
    from tqdm import tqdm

    bar = tqdm(total=args.episodes, unit="episode")
    try:
        yield bar
    finally:
        bar.close()


def train(args: Args) -> Path:
    """Run training; returns the output folder."""
    validate(args)
    device = seed_everything(args)
    revision = code_revision()  # at start: the code this run trains with
    dirty = dirty_model_paths() if revision.endswith("+dirty") else []
    out = open_run(args)
    warm_up()
    features.warm_up()

    trainer = Trainer(args, device)
    env = PackingEnv(
        args.dataset,
        args.base_seed,
        args.k,
        features.check_reduction(args.reduction),
        args.weights(),
        candidates=args.candidates,
        feature_set=args.features,
    )
    env.reset(seed=args.seed)
    started = time.perf_counter()
    demo, demo_info = demonstrations(args, env)
    demo_seconds = time.perf_counter() - started
    pretrain(trainer, demo, args.pretrain_updates)
    if demo is not None:
        demo_info["bc_agreement"] = agreement(trainer, demo)
    tau = RunningMean(args.tau_init)
    validation = Validation(args, out, env.support)
    if demo is not None:  # the BC-only network: validated (episode -1) and kept as bc.pt for the ablation
        validation.run(trainer, env, -1, tau.value)
        trainer.checkpoint(out / "checkpoints" / "bc.pt", -1, {"validation": validation.rows[-1], "tau": tau.value})

    log = EpisodeLog(out / "log.csv")
    try:
        with progress_bar(args) as bar:
            for index in range(args.episodes):
                eps = args.epsilon(index)
                row = play_and_learn(trainer, env, index, eps, tau, demo)
                log.write(row)
                if (index + 1) % args.eval_every == 0 or index + 1 == args.episodes:
                    validation.run(trainer, env, index, tau.value)
                    title = f"PackMan ({args.reduction}, {args.features}, {args.candidates}) on {args.dataset}"
                    plots.learning_curve(log.rows, validation.rows, out / "learning_curve.png", title)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(
                        fill=f"{row['fill']:.3f}",
                        heuristic=f"{row['heuristic_fill']:.3f}",
                        tau=f"{tau.value:.3f}",
                        eps=f"{eps:.2f}",
                    )
    finally:
        log.close()

    sweeps = {}
    if trainer.args.min_advantages:
        for name in ("best", "bc"):
            path = out / "checkpoints" / f"{name}.pt"
            if path.exists():
                sweeps[name] = choose_min_advantage(trainer, env, validation, path)
    summary = {
        "seconds": time.perf_counter() - started,
        "min_advantage_sweeps": sweeps,
        "demo_seconds": demo_seconds,
        "steps": trainer.steps,
        "updates": trainer.updates,
        "code_revision": revision,
        "code_dirty_paths": dirty,
        **demo_info,
        "best_validation": validation.best(),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return out


def sweep(out: Path | str) -> dict[str, list[dict[str, Any]]]:
    """The min_advantage sweep of a finished run (its args.json, best.pt and bc.pt), added to its
    summary.json: for runs that trained without one."""
    out = Path(out)
    known = {f.name for f in dataclasses.fields(Args)}
    saved = json.loads((out / "args.json").read_text())
    values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in saved.items() if k in known}
    args = Args(**values)
    device = seed_everything(args)
    warm_up()
    features.warm_up()
    trainer = Trainer(args, device)
    env = PackingEnv(
        args.dataset, args.base_seed, args.k, features.check_reduction(args.reduction), args.weights(),
        candidates=args.candidates, feature_set=args.features,
    )
    validation = Validation(args, out, env.support)
    sweeps = {
        name: choose_min_advantage(trainer, env, validation, out / "checkpoints" / f"{name}.pt")
        for name in ("best", "bc")
        if (out / "checkpoints" / f"{name}.pt").exists()
    }
    summary_path = out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    summary["min_advantage_sweeps"] = sweeps
    summary_path.write_text(json.dumps(summary, indent=1))
    return sweeps


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    out = train(args)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
