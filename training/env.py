"""A Gymnasium environment over the engine's ShipmentState: PackMan's view of a shipment.

    env = PackingEnv(k=10, reduction="max")
    obs, info = env.reset(seed=1, options={"index": 0})
    obs, reward, terminated, truncated, info = env.step(action)

- Observation: {"candidates": float32 (K, F) rows of service.policies.features.candidate_features
  (feature set `feature_set`, F = features.n_features of it) for the top-K placements of the current
  box by the `candidates` policy (service.policies.packman.CANDIDATE_POLICIES: "walle_seed", the
  default, or "feature_score"; zero rows past the last candidate),
  "mask": int8 (K,) 1 for a real candidate}. Action: Discrete(K), an index into the candidates.
  An action on a masked (missing) candidate falls back to candidate 0, WallE's own choice, and
  info["fallback"] is True: Gymnasium's checker samples any action of the space.
- Reward: the step reward of training.rewards (seed eq. 2). The terminal reward (eq. 3) needs
  tau, the trainer's running mean, and is propagated back through the whole episode, so the env
  does not add it: at termination info["terminal_reward"] = fill - self.tau, and the trainer
  (training.train_packman) adds rho^(T-t) * zeta to each stored step.
- Episodes: boxes arrive one by one; a box with no candidate (fits nowhere and no container may
  open, or larger than the container) is skipped and counted in info["unplaced"] (an episode with
  stop_at_first_unplaced ends there instead), so every observation has >= 1 candidate, except
  the degenerate episode in which no box at all can be placed: its first observation is all
  masked and the first step terminates with reward 0.
- terminated: no box left. truncated: never (an episode is finite by construction).
- info: fill, containers_used, unplaced, placed, box (index of the current box), candidates.

Seeds: episodes come from training.seeds (`training_episode`), which keeps training off the evaluation
seeds; dataset "mix" draws them from training.mix (several container sizes and box distributions,
each episode with its own support rule). Without options["index"], reset draws the index from the
env's seeded np_random. options["support"] (with options["episode"]) overrides the env's support
for that episode.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from service.engine import Box, InvalidInput, Placement, ShipmentState, Support
from service.policies.features import (
    DEFAULT_K,
    FeatureSet,
    Reduction,
    candidate_features,
    check_feature_set,
    check_reduction,
    n_features,
    walle_stability,
)
from service.policies.packman import candidate_policy

from .datasets import Episode
from .mix import mix_episode, training_item
from .rewards import RewardWeights, step_reward, terminal_reward
from .seeds import TRAIN_DATASETS, TRAIN_SEED_MIN, SeedOverlap, training_episode


class PackingEnv(gym.Env[dict[str, np.ndarray], int]):
    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (gymnasium's class attribute)

    def __init__(
        self,
        dataset: str = "cut",
        base_seed: int = TRAIN_SEED_MIN,
        k: int = DEFAULT_K,
        reduction: Reduction = "max",
        weights: RewardWeights | None = None,
        tau: float = 0.0,
        support: Support | str = Support.CORNERS,
        candidates: str = "walle_seed",
        feature_set: FeatureSet | str = "v1",
    ):
        if k < 1:
            raise ValueError("k must be >= 1")
        if base_seed < TRAIN_SEED_MIN:
            raise SeedOverlap(f"base_seed must be >= {TRAIN_SEED_MIN}, got {base_seed}")
        if dataset not in (*TRAIN_DATASETS, "mix"):
            raise ValueError(f"dataset must be one of {(*TRAIN_DATASETS, 'mix')}, got {dataset!r}")
        self.dataset = dataset
        self.base_seed = base_seed
        self.k = k
        self.reduction = check_reduction(reduction)
        self.weights = weights or RewardWeights()
        self.tau = tau
        """The terminal reward's baseline; the trainer updates it between episodes."""
        self.support = Support.parse(support)
        self.candidate_name = candidates
        self.ranker = candidate_policy(candidates)
        self.feature_set = check_feature_set(feature_set)
        self.n_features = n_features(self.feature_set)
        self.action_space = spaces.Discrete(k)  # type: ignore[assignment]  # gymnasium's generic Space[int]
        self.observation_space = spaces.Dict(  # type: ignore[assignment]
            {
                "candidates": spaces.Box(-np.inf, np.inf, shape=(k, self.n_features), dtype=np.float32),
                "mask": spaces.MultiBinary(k),
            }
        )
        self.episode: Episode | None = None
        self.state: ShipmentState | None = None
        self._box = 0
        self._candidates: list[Placement] = []
        self._features = np.zeros((0, self.n_features), dtype=np.float32)
        self._unplaced = 0
        self._done = True
        self.episode_support = self.support
        """The support rule of the current episode (the env's, or the mix item's / options' own)."""

    # -- gymnasium API -------------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        support = Support.parse(options.get("support", self.support))
        if "episode" in options:
            episode = options["episode"]
            if not isinstance(episode, Episode):
                raise TypeError("options['episode'] must be a training.datasets.Episode")
        else:
            index = int(options["index"]) if "index" in options else int(self.np_random.integers(0, 1_000_000))
            if self.dataset == "mix":
                episode, support = mix_episode(training_item(index, self.base_seed))
            else:
                episode = training_episode(self.dataset, index, self.base_seed)
        self.episode = episode
        self.episode_support = support
        self.state = ShipmentState(episode.container, episode.max_containers, support)
        self._box = -1
        self._unplaced = 0
        self._done = False
        self._advance()
        return self._obs(), self._info()

    def step(self, action: int) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._done or self.state is None:
            raise RuntimeError("step() called on a finished episode: call reset()")
        state = self.state
        if not self._candidates:  # the degenerate episode: nothing placeable at all
            self._done = True
            info = self._info()
            info["terminal_reward"] = terminal_reward(state, self.tau)
            return self._obs(), 0.0, True, False, info
        a = int(action)
        fallback = not 0 <= a < len(self._candidates)
        p = self._candidates[0 if fallback else a]
        if self.candidate_name != "walle_seed":
            # eq. 2's stability term is the seed's S whatever ranked the candidates
            p = dataclasses.replace(p, score=float(walle_stability(state, [p])[0]))
        before = state.heights[p.container].copy() if p.container < state.n_open else None
        state.place(p)
        if before is None:
            before = np.zeros_like(state.heights[p.container])
        reward = step_reward(before, state, p, self.weights)
        self._advance()
        info = self._info()
        info["fallback"] = fallback
        info["placement"] = p
        if self._done:
            info["terminal_reward"] = terminal_reward(state, self.tau)
        return self._obs(), float(reward), self._done, False, info

    # -- internals ------------------------------------------------------------------------------------

    def _advance(self) -> None:
        """Move to the next box that has candidates; mark done when none is left."""
        assert self.episode is not None and self.state is not None
        boxes = self.episode.boxes
        while True:
            self._box += 1
            if self._box >= len(boxes):
                self._set_candidates(None, [])
                # with nothing placed yet (the degenerate episode) the first step() terminates
                self._done = self.state.boxes_placed > 0
                return
            box = boxes[self._box]
            try:
                cands = self.ranker.rank(self.state, box, self.k)
            except InvalidInput:
                cands = []  # larger than the container in every allowed orientation
            if cands:
                self._set_candidates(box, cands)
                return
            self._unplaced += 1
            if self.episode.stop_at_first_unplaced:
                self._set_candidates(None, [])
                self._done = self.state.boxes_placed > 0
                return

    def _set_candidates(self, box: Box | None, cands: list[Placement]) -> None:
        assert self.state is not None
        self._candidates = cands
        if box is None or not cands:
            self._features = np.zeros((0, self.n_features), dtype=np.float32)
        else:
            self._features = candidate_features(self.state, box, cands, self.reduction, self.k, self.feature_set)

    def _obs(self) -> dict[str, np.ndarray]:
        n = len(self._candidates)
        feats = np.zeros((self.k, self.n_features), dtype=np.float32)
        feats[:n] = self._features
        mask = np.zeros(self.k, dtype=np.int8)
        mask[:n] = 1
        return {"candidates": feats, "mask": mask}

    def _info(self) -> dict[str, Any]:
        assert self.state is not None
        return {
            "fill": self.state.fill,
            "containers_used": self.state.containers_used,
            "unplaced": self._unplaced,
            "placed": self.state.boxes_placed,
            "box": self._box,
            "candidates": len(self._candidates),
        }

    @property
    def candidates(self) -> list[Placement]:
        """The current box's candidates (what the observation's rows describe)."""
        return list(self._candidates)

    @property
    def upcoming(self) -> tuple[Box, ...]:
        """The boxes after the current one (what an offline expert may look at; never served)."""
        assert self.episode is not None
        return self.episode.boxes[self._box + 1 :]

    @property
    def features(self) -> np.ndarray:
        """The current candidates' feature rows, float32 (n, F), n = number of candidates."""
        return self._features
