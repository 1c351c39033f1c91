"""The PackMan environment (training/env.py): Gymnasium's checker, the episode protocol, the seed split."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from service.engine import Box, ContainerSpec, ShipmentState
from service.policies import FeatureScore, WallESeed, features
from tests.checker import replay
from tests.engine.helpers import as_row, given
from training.datasets import Episode, cut_episodes
from training.datasets import episodes as dataset
from training.env import PackingEnv
from training.mix import KIND_NAMES, MixItem, mix_episode, training_item
from training.seeds import EVAL_SEED, TRAIN_SEED_MIN, SeedOverlap, training_episode

SMALL = ContainerSpec(20, 15, 15)


def small_episode(seed: int = 1) -> Episode:
    return next(cut_episodes(1, seed=seed, n_containers=2, container=SMALL, max_containers=4, min_side=3, max_side=8))


@pytest.mark.filterwarnings("ignore:.*infinity")  # the rows hold unbounded ratios (e.g. the stability score)
def test_gymnasium_checker() -> None:
    env = PackingEnv(k=4)
    check_env(env, skip_render_check=True)


def test_episode_runs_to_the_end_and_is_legal() -> None:
    env = PackingEnv(k=10, reduction="aggregate")
    ep = small_episode()
    obs, info = env.reset(seed=0, options={"episode": ep})
    assert obs["candidates"].shape == (10, features.N_FEATURES) and obs["mask"].sum() >= 1
    assert info == {
        "fill": 0.0,
        "containers_used": 0,
        "unplaced": 0,
        "placed": 0,
        "box": 0,
        "candidates": info["candidates"],
    }
    rng = np.random.default_rng(0)
    done, steps, total = False, 0, 0.0
    while not done:
        n = int(obs["mask"].sum())
        assert np.all(obs["candidates"][n:] == 0)
        np.testing.assert_array_equal(obs["candidates"][:n], env.features)
        obs, reward, done, truncated, info = env.step(int(rng.integers(0, n)))
        assert not truncated and not info["fallback"]
        steps += 1
        total += reward
    assert steps == info["placed"] == len(ep.boxes) - info["unplaced"]
    assert info["fill"] == pytest.approx(env.state.fill)  # type: ignore[union-attr]
    assert info["terminal_reward"] == pytest.approx(info["fill"] - env.tau)
    assert np.isfinite(total)
    state = env.state
    assert state is not None
    replay((20, 15, 15), [as_row(p) for p in state.placements], "corners", 4, [given(b) for b in ep.boxes])
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_a_weighted_episode_keeps_payload_and_loads() -> None:
    """Random actions among the constrained candidates; the checker replays the weights."""
    (ep,) = dataset("parcels-weighted", 1)
    ep = Episode(ep.name, ep.container, ep.max_containers, ep.boxes[:80])
    env = PackingEnv(k=10)
    obs, _ = env.reset(seed=0, options={"episode": ep})
    rng = np.random.default_rng(1)
    done = False
    placed: list[Box] = []
    while not done:
        box = ep.boxes[env._box]  # the box the candidates are for
        obs, _, done, _, _ = env.step(int(rng.integers(0, int(obs["mask"].sum()))))
        placed.append(box)
    state = env.state
    assert state is not None and state.boxes_placed == len(placed) > 60
    c = ep.container
    replay((c.length, c.width, c.height), [as_row(p) for p in state.placements], "corners", ep.max_containers,
           [given(b) for b in placed], max_weight=c.max_weight)


def test_masked_action_falls_back_to_walle() -> None:
    env = PackingEnv(k=10)
    ep = Episode("one", SMALL, 1, (Box(20, 15, 15), Box(1, 1, 1)))
    obs, _ = env.reset(options={"episode": ep})
    assert obs["mask"].sum() == 1  # the full-size box fits one way only
    _, _, done, _, info = env.step(7)
    assert info["fallback"] and done
    assert info["unplaced"] == 1  # the small box fits nowhere once the single container is full
    first = WallESeed().choose(ShipmentState(SMALL, 1), Box(20, 15, 15))
    assert env.state is not None and env.state.placements[0] == first


def test_degenerate_episode_terminates_at_first_step() -> None:
    env = PackingEnv(k=3)
    obs, info = env.reset(options={"episode": Episode("big", SMALL, 1, (Box(30, 30, 30),))})
    assert obs["mask"].sum() == 0 and info["unplaced"] == 1
    _, reward, done, _, info = env.step(0)
    assert done and reward == 0.0 and info["terminal_reward"] == -env.tau


def test_training_seeds_never_reach_evaluation_seeds() -> None:
    assert TRAIN_SEED_MIN > EVAL_SEED + 50
    with pytest.raises(SeedOverlap):
        training_episode("cut", -1)
    with pytest.raises(SeedOverlap):
        training_episode("cut", 0, base_seed=EVAL_SEED)
    with pytest.raises(SeedOverlap):
        PackingEnv(base_seed=0)
    evaluation = {tuple(b for b in e.boxes) for e in cut_episodes(3, seed=EVAL_SEED)}
    train = {training_episode("cut", i).boxes for i in range(3)}
    assert not evaluation & train
    assert training_episode("cut", 5).name == f"cut-{TRAIN_SEED_MIN + 5}-0"


def test_reset_is_deterministic_by_seed_and_index() -> None:
    env = PackingEnv(k=5)
    a, _ = env.reset(seed=3)
    first = env.episode
    b, _ = env.reset(seed=3)
    assert env.episode == first
    np.testing.assert_array_equal(a["candidates"], b["candidates"])
    env.reset(options={"index": 2})
    assert env.episode == training_episode("cut", 2)


def test_mix_episodes_carry_their_support_and_feature_score_candidates() -> None:
    env = PackingEnv("mix", k=10, candidates="feature_score", feature_set="v2")
    seen = set()
    for index in range(len(KIND_NAMES)):
        obs, _ = env.reset(options={"index": index})
        item = training_item(index)
        episode, support = mix_episode(item)
        assert env.episode == episode and env.episode_support == support and env.state is not None
        assert env.state.support == support
        seen.add((episode.container.length, episode.container.width, episode.container.height, support))
        assert obs["candidates"].shape == (10, features.n_features("v2"))
        box = env.episode.boxes[0]
        assert env.candidates == FeatureScore().rank(ShipmentState(episode.container, episode.max_containers, support),
                                                     box, 10)
        assert env.upcoming == env.episode.boxes[1:]
        _, reward, _, _, info = env.step(0)
        assert np.isfinite(reward) and info["placement"] == env.state.placements[0]
    assert len(seen) >= 7  # four cut sizes, RS in two rules, pallets, BR's container


def test_mix_seeds_are_disjoint_and_never_evaluation_seeds() -> None:
    from training.mix import demonstration_mix, validation_mix

    train = {training_item(i).seed for i in range(2000)}
    demo = {item.seed for item in demonstration_mix(200)}
    val = {item.seed for item in validation_mix(200)}
    assert min(train) >= TRAIN_SEED_MIN and not train & demo and not train & val and not demo & val
    with pytest.raises(SeedOverlap):
        mix_episode(MixItem("cut80", EVAL_SEED))
    with pytest.raises(SeedOverlap):
        training_item(-1)
