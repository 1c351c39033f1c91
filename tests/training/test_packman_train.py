"""A few-step PackMan training run (seconds, on the short rs episodes and on the mix): it writes its log,
curve and checkpoints, clones the expert (BC) and then learns from the replay and the demonstrations
(DQN), keeps the v1 recipe working, and refuses seeds that would overlap evaluation."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from service.policies import features
from training.mix import KIND_NAMES
from training.qnet import QNet, ViewQNet, make_qnet
from training.seeds import TRAIN_SEED_MIN
from training.train_packman import Args, Replay, Trainer, parse_args, teacher_action, train, validate


def tiny_args(out: Path, **changes: object) -> Args:
    base = dict(
        dataset="rs",
        episodes=2,
        warmup_steps=5,
        batch=8,
        buffer_steps=2_000,
        train_every=2,
        target_sync=10,
        eval_every=1,
        val_episodes=1,
        demo_episodes=1,
        pretrain_updates=5,
        demo_batch=4,
        hidden=(16,),
        expert_k=3,
        expert_horizon=4,
        min_advantages=(0.0, 0.01),
        out=str(out),
        progress=False,
    )
    base.update(changes)
    return Args(**base)  # type: ignore[arg-type]


def test_smoke_run_writes_everything_and_learns(tmp_path: Path) -> None:
    out = train(tiny_args(tmp_path / "run"))
    rows = list(csv.DictReader((out / "log.csv").open()))
    assert [int(r["episode"]) for r in rows] == [0, 1]
    assert all(0 < float(r["fill"]) <= 1 and 0 < float(r["heuristic_fill"]) <= 1 for r in rows)
    assert float(rows[1]["tau"]) == pytest.approx(float(rows[0]["fill"]))  # tau: mean of past episodes
    assert float(rows[0]["tau"]) == pytest.approx(0.7)  # tau_init before the first one
    assert rows[1]["loss"] != "" and np.isfinite(float(rows[1]["loss"]))
    assert (out / "learning_curve.png").stat().st_size > 1000
    summary = json.loads((out / "summary.json").read_text())
    assert summary["updates"] > 5 and summary["demo_steps"] > 0 and 0 <= summary["bc_agreement"] <= 1
    ckpt = torch.load(out / "checkpoints" / "best.pt", weights_only=False)
    assert ckpt["n_features"] == features.n_features("v2") and ckpt["args"]["candidates"] == "feature_score"
    net = QNet(ckpt["n_features"], tuple(ckpt["args"]["hidden"]))
    net.load_state_dict(ckpt["net"])
    torch.manual_seed(0)  # the run's seed: this is the network it started from
    initial = QNet(ckpt["n_features"], (16,))
    assert any(
        not torch.equal(a, b) for a, b in zip(net.state_dict().values(), initial.state_dict().values(), strict=True)
    )
    # the BC-only network (episode -1, also kept as bc.pt), then one row per DQN validation
    assert [int(r["episode"]) for r in csv.DictReader((out / "validation.csv").open())] == [-1, 0, 1]
    assert torch.load(out / "checkpoints" / "bc.pt", weights_only=False)["episode"] == -1
    assert "min_advantage_fixed_up" not in ckpt  # no box of the cut validation keeps one side up


def test_bc_then_dqn_on_the_mix_with_cross_entropy(tmp_path: Path) -> None:
    # every kind of the mix once for validation, two demonstrations, two DQN episodes
    out = train(
        tiny_args(tmp_path / "mix", dataset="mix", val_episodes=len(KIND_NAMES), demo_episodes=2, bc_loss="ce")
    )
    val = list(csv.DictReader((out / "validation.csv").open()))
    assert [int(r["episode"]) for r in val] == [-1, 0, 1]
    assert len(val[0]["fills"].split()) == len(KIND_NAMES) == len(val[0]["heuristic_fills"].split())
    rows = list(csv.DictReader((out / "log.csv").open()))
    assert len(rows) == 2 and all(int(r["steps"]) > 0 for r in rows)
    assert json.loads((out / "summary.json").read_text())["best_validation"] is not None
    # the mix's validation holds this-side-up boxes (rs_upright, parcels): their threshold is swept too
    ckpt = torch.load(out / "checkpoints" / "best.pt", weights_only=False)
    assert ckpt["min_advantage"] in (0.0, 0.01) and ckpt["min_advantage_fixed_up"] in (0.0, 0.01)
    assert [r["min_advantage"] for r in ckpt["min_advantage_fixed_up_sweep"]] == [0.0, 0.01]


def test_bc_only_and_the_v1_recipe(tmp_path: Path) -> None:
    cache = tmp_path / "demos.npz"
    out = train(tiny_args(tmp_path / "bc", episodes=0, demo_cache=str(cache)))
    assert [int(r["episode"]) for r in csv.DictReader((out / "validation.csv").open())] == [-1]
    again = train(tiny_args(tmp_path / "bc2", episodes=0, demo_cache=str(cache)))  # from the cache
    first, second = (json.loads((o / "summary.json").read_text()) for o in (out, again))
    assert first["demo_steps"] == second["demo_steps"] > 0 and second["demo_seconds"] < first["demo_seconds"]
    assert first["bc_agreement"] == second["bc_agreement"]  # the same demonstrations, the same seed
    with pytest.raises(ValueError, match="demo cache"):
        train(tiny_args(tmp_path / "bc3", episodes=0, demo_cache=str(cache), expert_horizon=5))
    assert not (out / "log.csv").read_text().strip()
    v1 = train(tiny_args(tmp_path / "v1", candidates="walle_seed", features="v1", teacher="tallest", episodes=1))
    ckpt = torch.load(v1 / "checkpoints" / "best.pt", weights_only=False)
    assert ckpt["n_features"] == features.N_FEATURES


def test_a_v3_demo_cache_serves_a_v2_run_with_the_same_decisions(tmp_path: Path) -> None:
    cache = tmp_path / "demos-v3.npz"
    v3 = train(tiny_args(tmp_path / "v3", episodes=0, features="v3", demo_cache=str(cache)))
    v2 = train(tiny_args(tmp_path / "v2", episodes=0, features="v2", demo_cache=str(cache)))
    first, second = (json.loads((o / "summary.json").read_text()) for o in (v3, v2))
    assert first["demo_steps"] == second["demo_steps"] > 0 and second["demo_seconds"] < first["demo_seconds"]
    assert first["teacher_rank0_share"] == second["teacher_rank0_share"]
    for run, feature_set in ((v3, "v3"), (v2, "v2")):
        ckpt = torch.load(run / "checkpoints" / "bc.pt", weights_only=False)
        assert ckpt["n_features"] == features.n_features(feature_set)
    with pytest.raises(ValueError, match="demo cache"):  # v1 rows are not a prefix of v3's
        train(tiny_args(tmp_path / "v1", episodes=0, features="v1", demo_cache=str(cache)))
    assert features.extends("v3", "v2") and features.extends("v2", "v2") and not features.extends("v2", "v3")


def test_the_cnn_trains_clones_and_acts_on_running_statistics(tmp_path: Path) -> None:
    out = train(tiny_args(tmp_path / "cnn", net="cnn", hidden=(16, 8), dataset="mix", val_episodes=2, demo_episodes=2))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["updates"] > 5 and 0 <= summary["bc_agreement"] <= 1
    ckpt = torch.load(out / "checkpoints" / "bc.pt", weights_only=False)
    assert ckpt["args"]["net"] == "cnn"
    net = make_qnet("cnn", ckpt["n_features"], (16, 8))
    net.load_state_dict(ckpt["net"])
    assert isinstance(net, ViewQNet)
    # the demonstrations moved the extras' running statistics away from batch norm's initial (0, 1)
    assert not torch.allclose(net.norm.running_mean, torch.zeros_like(net.norm.running_mean))
    net.eval()
    rows = torch.rand(10, ckpt["n_features"])
    with torch.no_grad():  # in eval mode a candidate's Q does not depend on the other candidates
        assert torch.allclose(net(rows)[:3], net(rows[:3]), atol=1e-6)
        assert net(rows.reshape(2, 5, -1)).shape == (2, 5)
    trainer = Trainer(tiny_args(tmp_path / "t", net="cnn", hidden=(16, 8)), torch.device("cpu"))
    trainer.net.load_state_dict(ckpt["net"])
    q = trainer.q(rows.numpy())  # acting: running statistics, whatever the other candidates
    np.testing.assert_allclose(trainer.q(rows[:3].numpy()), q[:3], atol=1e-6)
    assert trainer.net.training  # and back to training mode for the next update
    with pytest.raises(ValueError, match="net"):
        validate(Args(net="transformer"))


def test_a_deferring_network_plays_each_validation_episode_as_the_heuristic_under_its_own_support(
    tmp_path: Path,
) -> None:
    # an episode of support "none" (Support.NONE == 0, which an `or` once replaced by the env's corners)
    from service.engine import Support
    from training.env import PackingEnv
    from training.mix import mix_episode, validation_mix
    from training.train_packman import greedy_episode, heuristic_episode

    item = next(i for i in validation_mix(18) if i.kind == "rs_none" and i.seed == 900010)
    episode, support = mix_episode(item)
    assert support is Support.NONE
    args = tiny_args(tmp_path / "t", dataset="mix")
    trainer = Trainer(args, torch.device("cpu"))
    env = PackingEnv("mix", args.base_seed, args.k, "max", args.weights(), candidates=args.candidates,
                     feature_set=args.features)
    played = greedy_episode(trainer, env, episode, support, min_advantage=1e9)  # always the first candidate
    assert env.episode_support is Support.NONE
    expected = heuristic_episode(args.candidates, episode, support)
    # the env re-scores each placement with the seed's S (eq. 2's term): compare where the boxes went
    where = [dataclasses.replace(p, score=None) for p in played.placements]
    assert where == [dataclasses.replace(p, score=None) for p in expected.placements]
    assert played.fill == expected.fill


def test_same_seed_same_run(tmp_path: Path) -> None:
    a = train(tiny_args(tmp_path / "a", episodes=1, teacher="none"))
    b = train(tiny_args(tmp_path / "b", episodes=1, teacher="none"))
    ra = next(csv.DictReader((a / "log.csv").open()))
    rb = next(csv.DictReader((b / "log.csv").open()))
    assert (ra["fill"], ra["return"], ra["steps"]) == (rb["fill"], rb["return"], rb["steps"])


def test_args_refuse_evaluation_seeds_and_unknown_options() -> None:
    with pytest.raises(ValueError, match="base_seed"):
        validate(Args(base_seed=TRAIN_SEED_MIN - 1))
    with pytest.raises(ValueError, match="reduction"):
        validate(Args(reduction="mean"))
    with pytest.raises(ValueError, match="teacher"):
        validate(Args(teacher="oracle"))
    with pytest.raises(ValueError, match="candidates"):
        validate(Args(candidates="oracle"))
    with pytest.raises(ValueError, match="feature set"):
        validate(Args(features="v9"))
    with pytest.raises(ValueError, match="BC only"):
        validate(Args(episodes=0, teacher="none"))
    args = parse_args(["--reduction", "aggregate", "--episodes", "7", "--hidden", "32", "16", "--no-progress"])
    assert (args.reduction, args.episodes, args.hidden, args.progress) == ("aggregate", 7, (32, 16), False)


def test_replay_next_state_is_the_following_step() -> None:
    r = Replay(5, 2, 3)
    feats = [np.full((2, 3), t, dtype=np.float16) for t in range(4)]
    r.push_episode(feats, [0, 1, 0, 1], np.arange(4, dtype=np.float64))
    r.push_episode(feats[:3], [1, 1, 1], np.arange(3, dtype=np.float64))
    # capacity 5: slots hold steps 2, 3 of the first episode and all 3 of the second, ring-wrapped
    assert r.size == 5 and r.ptr == 2
    assert r.done.tolist() == [False, True, False, True, False]
    assert r.feats[0, 0, 0] == 1 and r.feats[2, 0, 0] == 2 and r.feats[3, 0, 0] == 3


def test_tallest_teacher() -> None:
    class C:
        def __init__(self, dz: int):
            self.dz = dz

    assert teacher_action([C(5), C(9), C(9), C(2)]) == 1
    assert teacher_action([C(5)]) == 0


def test_sign_test_is_the_exact_binomial() -> None:
    from training.ablation import episode_key, sign_test

    assert sign_test(0, 0) == 1.0
    assert sign_test(5, 0) == pytest.approx(2 / 32)
    assert sign_test(3, 3) == 1.0
    assert sign_test(8, 2) == pytest.approx(2 * (1 + 10 + 45) / 1024)
    # cut and IMM: fewer containers first, then fill; fill suites: fill alone
    assert episode_key("ratio", 12, 0.7) > episode_key("ratio", 13, 0.9)
    assert episode_key("fill", 1, 0.8) > episode_key("fill", 1, 0.7)
