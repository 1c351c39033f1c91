"""The learners' episodes never touch the evaluation (or tuning) episodes, and the cut generator's
perfect packing, placed bottom-up, is legal and fills the containers exactly."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from service.engine import Box
from tests.checker import replay
from training.datasets import cut_episodes, cut_packing
from training.learners import cloning, hierarchical, policy_gradient, stability_net
from training.learners.common import learner_episode, learner_episodes, learner_validation
from training.seeds import DEMO_SEED, EVAL_SEED, TRAIN_SEED_MIN, TUNING_SEED, SeedOverlap, check_training_seeds
from training.suites import suite


@pytest.mark.parametrize("dataset", ["cut", "rs", "br-like"])
def test_learner_seeds_below_the_training_range_are_refused(dataset: str) -> None:
    with pytest.raises(SeedOverlap):
        learner_episode(dataset, EVAL_SEED)
    with pytest.raises(SeedOverlap):
        learner_episode(dataset, TRAIN_SEED_MIN - 1)
    with pytest.raises(SeedOverlap):
        learner_episodes(dataset, TRAIN_SEED_MIN - 5, 10)


def test_tuning_seed_and_demonstration_range_are_refused() -> None:
    with pytest.raises(SeedOverlap):
        learner_episode("br-like", TUNING_SEED)
    with pytest.raises(SeedOverlap):
        learner_episodes("cut", TUNING_SEED - 1, 3)
    with pytest.raises(ValueError, match="demonstration"):
        learner_episodes("cut", DEMO_SEED - 2, 3)
    with pytest.raises(ValueError, match=r"unknown|must be one of"):
        learner_episode("br1", TRAIN_SEED_MIN)  # the OR-Library files are evaluation data only


def test_every_learner_default_seed_range_is_a_training_range() -> None:
    for args in (stability_net.Args(), policy_gradient.Args(), hierarchical.Args()):
        episodes = getattr(args, "max_episodes", 0) or (
            getattr(args, "cut_episodes", 0) + getattr(args, "br_episodes", 0)
        )
        check_training_seeds(args.base_seed, episodes, 0)
        assert not args.base_seed <= TUNING_SEED < args.base_seed + episodes
    bc = cloning.Args()
    check_training_seeds(bc.base_seed, bc.episodes, 0)


@pytest.mark.parametrize(("dataset", "suite_name"), [("cut", "cut"), ("rs", "rs_corners"), ("br-like", "br1")])
def test_training_and_validation_episodes_share_no_box_sequence_with_evaluation(dataset: str, suite_name: str) -> None:
    evaluation = {ep.boxes for ep in suite(suite_name).episodes(count=5)}
    training = {ep.boxes for ep in learner_episodes(dataset, 20_000, 3)}
    validation = {ep.boxes for ep in learner_validation(dataset, 3)}
    assert not evaluation & training and not evaluation & validation and not training & validation


def test_perfect_packing_is_the_episode_bottom_up_and_legal() -> None:
    seed = 20_001
    pieces = cut_packing(seed)
    episode = next(cut_episodes(1, seed=seed))
    assert Counter((p.dx, p.dy, p.dz) for p in pieces) == Counter(b.sides for b in episode.boxes)
    keys = [(p.c, p.z) for p in pieces]
    assert keys == sorted(keys)  # bottom-up, container by container
    rows = [(p.c, p.x, p.y, p.z, p.dx, p.dy, p.dz) for p in pieces]
    grids = replay((80, 45, 45), rows, "full", 10)  # every piece rests on its whole footprint
    assert len(grids) == 10 and all(bool(g.all()) for g in grids)  # 100 % fill


def test_perfect_demonstration_shows_shuffled_sides_and_records_legal_steps() -> None:
    rng = np.random.default_rng(0)
    rows = cloning.perfect_demo(20_002, 1, rng, keep=True)
    pieces = cut_packing(20_002)
    assert len(rows) == len(pieces)
    shown = [r[3][2] for r in rows]
    assert any(b.sides != (p.dx, p.dy, p.dz) for b, p in zip(shown, pieces, strict=True))
    assert all(isinstance(b, Box) for b in shown)
    with pytest.raises(SeedOverlap):
        cloning.perfect_demo(EVAL_SEED, 1, rng)
