"""Which dataset seeds each purpose uses. Training, demonstrations, validation and evaluation never
share an episode:

    evaluation       dataset seed EVAL_SEED = 0, episodes 0..n-1 (training.evaluate's default seed)
    training         dataset seed base_seed + index, its episode 0; base_seed >= TRAIN_SEED_MIN and
                     base_seed + episodes <= DEMO_SEED
    demonstrations   dataset seeds DEMO_SEED + i, episode 0 (the teacher's warm start)
    validation       dataset seeds VAL_SEED + i, episode 0 (model selection)

Every episode but the evaluation's comes from `episode_at`, which refuses any seed below
TRAIN_SEED_MIN; the cut generator seeds its RNG with [seed, episode], so the sets are disjoint.
`check_training_seeds` refuses a run whose ranges would overlap, and `seed_ranges` is what a model's
manifest records.
"""

from __future__ import annotations

from typing import Any

from .datasets import Episode, cut_episodes, rs_episodes

EVAL_SEED = 0
"""Dataset seed of the evaluation episodes."""
EVAL_EPISODES = 50
TRAIN_SEED_MIN = 1000
"""Lowest dataset seed training (and everything but evaluation) may use."""
DEMO_SEED = 800_000
"""First dataset seed of the teacher's demonstration episodes (training seeds must stay below it)."""
TUNING_SEED = 2000
"""Dataset seed of the heuristic tuning suites (training/tune_policy.py): >= TRAIN_SEED_MIN, below DEMO_SEED."""
VAL_SEED = 900_000
"""First dataset seed of the validation episodes."""
TRAIN_DATASETS = ("cut", "rs")


class SeedOverlap(ValueError):
    """A training episode was asked for with an evaluation seed."""


def _overlap(seed: int) -> SeedOverlap:
    return SeedOverlap(f"training seeds must be >= {TRAIN_SEED_MIN} (evaluation uses seed {EVAL_SEED}); got {seed}")


def episode_at(dataset: str, seed: int) -> Episode:
    """Episode 0 of `dataset` with dataset seed `seed` (>= TRAIN_SEED_MIN)."""
    if seed < TRAIN_SEED_MIN:
        raise _overlap(seed)
    if dataset == "cut":
        return next(cut_episodes(1, seed=seed))
    if dataset == "rs":
        return next(rs_episodes(1, seed=seed))
    raise ValueError(f"training dataset must be one of {TRAIN_DATASETS}, got {dataset!r}")


def training_episode(dataset: str, index: int, base_seed: int = TRAIN_SEED_MIN) -> Episode:
    """Training episode `index`: dataset seed base_seed + index."""
    if index < 0:
        raise _overlap(base_seed + index)
    return episode_at(dataset, base_seed + index)


def demonstration_episodes(dataset: str, count: int) -> list[Episode]:
    return [episode_at(dataset, DEMO_SEED + i) for i in range(count)]


def validation_episodes(dataset: str, count: int) -> list[Episode]:
    return [episode_at(dataset, VAL_SEED + i) for i in range(count)]


def check_training_seeds(base_seed: int, episodes: int, demo_episodes: int) -> None:
    """ValueError unless training, demonstration and validation seeds stay in their own ranges."""
    if base_seed < TRAIN_SEED_MIN:
        raise ValueError(f"base_seed must be >= {TRAIN_SEED_MIN}: lower seeds are evaluation seeds")
    if base_seed + episodes > DEMO_SEED:
        raise ValueError(f"training seeds base_seed + index must stay below the demonstration seeds ({DEMO_SEED})")
    if demo_episodes > VAL_SEED - DEMO_SEED:
        raise ValueError("too many demonstration episodes: they would reach the validation seeds")


def seed_ranges(args: dict[str, Any]) -> dict[str, Any]:
    """The dataset seed ranges (inclusive) a training run with these args touched, and the evaluation's."""
    first = int(args["base_seed"])
    return {
        "training": [first, first + int(args["episodes"]) - 1],
        "demonstrations": [DEMO_SEED, DEMO_SEED + int(args.get("demo_episodes", 0)) - 1]
        if args.get("teacher", "none") != "none"
        else None,
        "validation": [VAL_SEED, VAL_SEED + int(args.get("val_episodes", 0)) - 1],
        "evaluation": f"cut seed {EVAL_SEED} episodes 0..n-1; thpack1 box order seed {EVAL_SEED}",
    }
