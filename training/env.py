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
from dataclasses import dataclass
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

from .anchors import best_in_window, container_heights, placement_at, pooled_view, target_container
from .datasets import Episode
from .mix import mix_episode, training_item
from .rewards import RewardWeights, step_reward, terminal_reward
from .seeds import TRAIN_DATASETS, TRAIN_SEED_MIN, SeedOverlap, training_episode


def given_episode_or_index(options: dict[str, Any], rng: np.random.Generator) -> Episode | int:
    """What a reset plays: options["episode"] (checked to be an Episode), else the training index to
    draw, options["index"] or a random one from the env's generator."""
    if "episode" in options:
        episode = options["episode"]
        if not isinstance(episode, Episode):
            raise TypeError("options['episode'] must be a training.datasets.Episode")
        return episode
    return int(options["index"]) if "index" in options else int(rng.integers(0, 1_000_000))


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
        chosen = given_episode_or_index(options, self.np_random)
        if isinstance(chosen, Episode):
            episode = chosen
        else:
            index = chosen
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
        assert self.episode is not None
        state.place(p, self.episode.boxes[self._box])  # the box for its weight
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
    def box(self) -> Box:
        """The box in hand (the one the current candidates place)."""
        assert self.episode is not None
        return self.episode.boxes[self._box]

    @property
    def upcoming(self) -> tuple[Box, ...]:
        """The boxes after the current one (what an offline expert may look at; never served)."""
        assert self.episode is not None
        return self.episode.boxes[self._box + 1 :]

    @property
    def features(self) -> np.ndarray:
        """The current candidates' feature rows, float32 (n, F), n = number of candidates."""
        return self._features


# -- the learners' environment: the agent names a cell and an orientation -------------------------------

POSITION_GRID = (16, 12)
"""Blocks (along the length, along the width) of the pooled top view in a PositionEnv observation."""
MAX_ORIENTATIONS = 6
POSITION_OBS = POSITION_GRID[0] * POSITION_GRID[1] + 4 * MAX_ORIENTATIONS
"""Length of a PositionEnv observation vector."""
INFEASIBLE_MODES = ("retry", "discard")
REWARD_MODES = ("fill", "seed")


def position_observation(
    state: ShipmentState,
    c: int,
    box: Box,
    grid: tuple[int, int] = POSITION_GRID,
    window: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """float32 (grid[0] * grid[1] + 4 * MAX_ORIENTATIONS,): container c's top view (only the cells
    [x0, x1) x [y0, y1) of `window` where given), heights / H, max-pooled to `grid`
    (training.anchors.pooled_view), then per orientation slot (dx / L, dy / W, dz / H, 1) for each
    orientation of the box that fits the container and zeros past the last."""
    hm = container_heights(state, c)
    if window is not None:
        x0, x1, y0, y1 = window
        hm = hm[x0:x1, y0:y1]
    view = pooled_view(hm, state.container.height, grid)
    return np.concatenate([view.reshape(-1), orientation_slots(state, box)])


def orientation_slots(state: ShipmentState, box: Box) -> np.ndarray:
    """float32 (4 * MAX_ORIENTATIONS,): (dx / L, dy / W, dz / H, 1) per fitting orientation of the box, zeros after."""
    spec = state.container
    ext, _ = state.fitting_extents(box)
    slots = np.zeros((MAX_ORIENTATIONS, 4), dtype=np.float32)
    n = min(len(ext), MAX_ORIENTATIONS)
    slots[:n, 0] = ext[:n, 0] / spec.length
    slots[:n, 1] = ext[:n, 1] / spec.width
    slots[:n, 2] = ext[:n, 2] / spec.height
    slots[:n, 3] = 1.0
    return slots.reshape(-1)


def decode_position(action: np.ndarray, state: ShipmentState, box: Box) -> tuple[int, int, int]:
    """(o, x, y) from an action in [-1, 1]^3: a2 picks the fitting orientation (equal slices of [-1, 1]),
    a0 and a1 the minimum corner on [0, L - dx] and [0, W - dy], rounded to the nearest cell."""
    ext, _ = state.fitting_extents(box)
    a = np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[:3], -1.0, 1.0)
    o = min(int((a[2] + 1) / 2 * len(ext)), len(ext) - 1)
    dx, dy = int(ext[o, 0]), int(ext[o, 1])
    x = round(float((a[0] + 1) / 2 * (state.container.length - dx)))
    y = round(float((a[1] + 1) / 2 * (state.container.width - dy)))
    return o, x, y


def fitting_index(state: ShipmentState, box: Box, extent: tuple[int, int, int]) -> int:
    """The index among the box's fitting orientations (state.fitting_extents) of the one with extent
    (dx, dy, dz); ValueError where none has it."""
    ext, _ = state.fitting_extents(box)
    return [tuple(int(v) for v in row) for row in ext].index(extent)


def encode_position(p: Placement, state: ShipmentState, box: Box) -> np.ndarray:
    """The action in [-1, 1]^3 that decode_position maps to placement p (the centre of its orientation's
    slice): what behavioural cloning regresses on."""
    ext, _ = state.fitting_extents(box)
    o = fitting_index(state, box, (p.dx, p.dy, p.dz))
    spec = state.container
    span_x, span_y = spec.length - p.dx, spec.width - p.dy
    ax = 2 * p.x / span_x - 1 if span_x else 0.0
    ay = 2 * p.y / span_y - 1 if span_y else 0.0
    ao = 2 * (o + 0.5) / len(ext) - 1
    return np.array([ax, ay, ao], dtype=np.float32)


@dataclass(frozen=True)
class PositionRules:
    """How a PositionEnv (and a served position policy) treats the agent's cell."""

    infeasible: str = "retry"
    """The seed's handling of an infeasible cell: "retry" (the same state again, up to `retries` tries,
    then the box is discarded) or "discard" (the box is discarded at once)."""
    retries: int = 3
    """Tries per box under "retry" (the first included)."""
    snap: int = 0
    """Heuristic correction: an infeasible cell is moved to the best-S feasible anchor within +-snap
    cells (every orientation; training.anchors.best_in_window) before it counts as infeasible; 0: off."""

    def __post_init__(self) -> None:
        if self.infeasible not in INFEASIBLE_MODES:
            raise ValueError(f"infeasible must be one of {INFEASIBLE_MODES}, got {self.infeasible!r}")
        if self.retries < 1 or self.snap < 0:
            raise ValueError("retries must be >= 1 and snap >= 0")


def resolve_cell(
    state: ShipmentState, c: int, box: Box, o: int, x: int, y: int, snap: int
) -> tuple[Placement | None, bool]:
    """(placement, snapped): the agent's cell if feasible, else with snap > 0 the best anchor within
    +-snap cells, else (None, False)."""
    p = placement_at(state, c, box, o, x, y)
    if p is not None:
        return p, False
    if snap > 0:
        q = best_in_window(state, c, box, x - snap, x + snap, y - snap, y + snap)
        if q is not None:
            return q, True
    return None, False


class PositionEnv(gym.Env[np.ndarray, np.ndarray]):
    """The learners' environment (training/learners/): the agent gives (i, j) and an orientation.

    - Container: training.anchors.target_container (the first open container with a feasible anchor,
      else a new one): the agent chooses where in it, never which container. A box with no target (it
      fits nowhere and no container may open, or it is larger than the container) is skipped and counted
      in info["unplaced"] as in PackingEnv (an episode with stop_at_first_unplaced ends there).
    - Observation: position_observation of the target container (float32 POSITION_OBS).
    - Action: Box([-1, 1]^3), decoded by decode_position; `step_cell` takes (o, x, y) directly.
    - Infeasible cells: PositionRules (snap first if on; then retry the same box or discard it). A
      discarded box counts in info["discarded"] (and in "unplaced"); on an episode with
      stop_at_first_unplaced the episode ends there (info["box_discarded"] says it happened on this step).
    - Reward ("fill"): the step reward of training.rewards (seed eq. 2) for a placed box, and
      `penalty` (negative) for an infeasible cell; a snapped cell gets both. ("seed"): the seed's
      hierarchical reward, +1 for a feasible cell and -3 for an infeasible one (a snapped cell: -3 + 1).
    - info: fill, containers_used, unplaced, discarded, placed, box, feasible (the cell as given),
      snapped, tries (of the current box).
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (gymnasium's class attribute)

    def __init__(
        self,
        dataset: str = "cut",
        base_seed: int = TRAIN_SEED_MIN,
        rules: PositionRules | None = None,
        reward: str = "fill",
        penalty: float = -0.02,
        weights: RewardWeights | None = None,
        support: Support | str = Support.CORNERS,
    ):
        if base_seed < TRAIN_SEED_MIN:
            raise SeedOverlap(f"base_seed must be >= {TRAIN_SEED_MIN}, got {base_seed}")
        if dataset not in TRAIN_DATASETS:
            raise ValueError(f"dataset must be one of {TRAIN_DATASETS}, got {dataset!r}")
        if reward not in REWARD_MODES:
            raise ValueError(f"reward must be one of {REWARD_MODES}, got {reward!r}")
        self.dataset = dataset
        self.base_seed = base_seed
        self.rules = rules or PositionRules()
        self.reward_mode = reward
        self.penalty = penalty
        self.weights = weights or RewardWeights()
        self.support = Support.parse(support)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=(POSITION_OBS,), dtype=np.float32
        )
        self.episode: Episode | None = None
        self.state: ShipmentState | None = None
        self.container = 0
        self._box = 0
        self._tries = 0
        self._unplaced = 0
        self._discarded = 0
        self._done = True

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        chosen = given_episode_or_index(options, self.np_random)
        episode = chosen if isinstance(chosen, Episode) else training_episode(self.dataset, chosen, self.base_seed)
        self.episode = episode
        self.state = ShipmentState(episode.container, episode.max_containers, self.support)
        self._box = -1
        self._unplaced = self._discarded = 0
        self._done = False
        self._advance()
        return self.observation(), self._info()

    @property
    def box(self) -> Box | None:
        """The box the agent places now (None once the episode is done)."""
        if self._done or self.episode is None:
            return None
        return self.episode.boxes[self._box]

    def observation(self) -> np.ndarray:
        box = self.box
        if box is None or self.state is None:
            return np.zeros(POSITION_OBS, dtype=np.float32)
        return position_observation(self.state, self.container, box)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        box = self.box
        if box is None or self.state is None:
            raise RuntimeError("step() called on a finished episode: call reset()")
        o, x, y = decode_position(action, self.state, box)
        return self.step_cell(o, x, y)

    def step_cell(self, o: int, x: int, y: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One try with the box in hand at fitting orientation o, minimum corner (x, y) of the target
        container; o = -1 stands for "no cell" (an agent that found nothing), treated as infeasible."""
        box, state = self.box, self.state
        if box is None or state is None:
            raise RuntimeError("step() called on a finished episode: call reset()")
        if o >= 0:
            p, snapped = resolve_cell(state, self.container, box, o, x, y, self.rules.snap)
        else:
            p, snapped = None, False
        feasible = p is not None and not snapped
        self._tries += 1
        infeasible_reward = -3.0 if self.reward_mode == "seed" else self.penalty
        reward = 0.0 if feasible else infeasible_reward
        discarded = False
        if p is not None:
            before = container_heights(state, p.container).copy()
            state.place(p, box)
            reward += 1.0 if self.reward_mode == "seed" else step_reward(before, state, p, self.weights)
            self._advance()
        elif self.rules.infeasible == "discard" or self._tries >= self.rules.retries:
            discarded = True
            self._discarded += 1
            self._unplaced += 1
            assert self.episode is not None
            if self.episode.stop_at_first_unplaced:
                self._done = True
            else:
                self._advance()
        info = self._info()
        info.update(feasible=feasible, snapped=snapped, box_discarded=discarded, placement=p)
        return self.observation(), float(reward), self._done, False, info

    def _advance(self) -> None:
        assert self.episode is not None and self.state is not None
        self._tries = 0
        boxes = self.episode.boxes
        while True:
            self._box += 1
            if self._box >= len(boxes):
                self._done = True
                return
            try:
                c = target_container(self.state, boxes[self._box])
            except InvalidInput:
                c = None  # larger than the container in every allowed orientation
            if c is not None:
                self.container = c
                return
            self._unplaced += 1
            if self.episode.stop_at_first_unplaced:
                self._done = True
                return

    def _info(self) -> dict[str, Any]:
        assert self.state is not None
        return {
            "fill": self.state.fill,
            "containers_used": self.state.containers_used,
            "unplaced": self._unplaced,
            "discarded": self._discarded,
            "placed": self.state.boxes_placed,
            "box": self._box,
            "tries": self._tries,
        }

