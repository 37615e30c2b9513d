"""mrta.rl: the training env, micro-batched PPO, the training loop (smoke runs, checkpoints,
exact resume after Ctrl-C) and the expert warm start."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from mrta import Allocator
from mrta.cli import main
from mrta.rl import train as training
from mrta.rl.checkpoint import load_checkpoint, load_network
from mrta.rl.envs import TrainingEnv
from mrta.rl.expert import collect_expert_states, warm_start
from mrta_plugins.bigcam.network import BiGCAMNet
from mrta_plugins.capam.network import CapAMNet

TINY = {"hidden": 8, "layers": 1, "powers": 2, "hops": 1, "heads": 2}


def tiny_config(model: str, out: Path, **changes) -> training.TrainConfig:
    options = {
        "model": model,
        "out": str(out),
        "tasks": 15,
        "robots": 3,
        "steps": 384,
        "seed": 3,
        "n_envs": 2,
        "n_steps": 128,
        "batch_size": 64,
        "micro_batch": 24,
        "epochs": 2,
        "lr": 3e-4,
        "arch": dict(TINY),
        "milestones": (200,),
        "threads": 1,
    }
    options.update(changes)
    return training.TrainConfig(**options)


def test_training_env_restores_an_episode_exactly() -> None:
    rng = np.random.default_rng(0)
    for action in ("task", "bigraph"):
        env = TrainingEnv(20, 4, action=action)
        env.reset(seed=7)
        for _ in range(2):  # into the second episode: the generator has moved on
            terminated = False
            while not terminated:
                if action == "task":
                    mask = env.observation()["action_mask"]
                    a = int(rng.choice(np.flatnonzero(mask)))
                else:
                    a = rng.normal(size=80).astype(np.float32)
                _, _, terminated, _, _ = env.step(a)
            env.reset()
        for _ in range(9):
            mask = env.observation()["action_mask"]
            env.step(
                int(np.flatnonzero(mask)[-1]) if action == "task" else np.zeros(80, np.float32)
            )
        saved = env.resume_state()
        twin = TrainingEnv(20, 4, action=action)
        obs = twin.restore(saved)
        for key, value in env.observation().items():
            assert np.array_equal(obs[key], value), key
        for _ in range(40):  # same future, episode boundary and next scenario included
            a = 0 if action == "task" else rng.normal(size=80).astype(np.float32)
            o1, r1, t1, _, _ = env.step(a)
            o2, r2, t2, _, _ = twin.step(a)
            assert r1 == r2 and t1 == t2 and all(np.array_equal(o1[k], o2[k]) for k in o1)
            if t1:
                o1, o2 = env.reset()[0], twin.reset()[0]
                assert all(np.array_equal(o1[k], o2[k]) for k in o1)


def test_restore_refuses_a_state_that_does_not_replay() -> None:
    env = TrainingEnv(10, 2)
    env.reset(seed=1)
    saved = env.resume_state()
    saved["actions"] = [999]
    with pytest.raises(ValueError, match="does not replay"):
        TrainingEnv(10, 2).restore(saved)


def test_micro_batches_give_the_minibatch_update(tmp_path: Path) -> None:
    results = []
    for micro in (None, 10):
        config = tiny_config(
            "capam", tmp_path / str(micro), steps=128, micro_batch=micro or 64, epochs=1
        )
        training._plan_rollout(config, log=lambda s: None)
        env = training.make_vec_env(config)
        model = training.build_model(config, env)
        model.micro_batch_size = micro
        model.learn(128)
        results.append({k: v.clone() for k, v in model.policy.net.state_dict().items()})
        env.close()
    for key in results[0]:
        torch.testing.assert_close(results[0][key], results[1][key], rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("model", ["capam", "bigcam"])
def test_cli_smoke_run_trains_checkpoints_and_runs(
    model: str, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / model
    steps = 2048 if model == "bigcam" else 1024
    code = main(
        [
            "train",
            model,
            "--tasks",
            "20",
            "--robots",
            "4",
            "--steps",
            str(steps),
            "--n-steps",
            "512",
            "--batch-size",
            "256",
            "--micro-batch",
            "256",
            "--epochs",
            "2",
            "--hidden",
            "16",
            "--heads",
            "4",
            "--threads",
            "1",
            "--seed",
            "1",
            "--checkpoint-every",
            "1024",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "model.pt" in printed and "curve.csv" in printed
    with open(out / "curve.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["timesteps"]) for r in rows] == list(range(512, steps + 1, 512))
    assert all(0.0 <= float(r["completion_mean"]) <= 1.0 for r in rows)
    assert all(float(r["steps_per_s"]) > 0 for r in rows)
    names = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert names == [training.CHECKPOINT_NAME.format(s) for s in range(1024, steps + 1, 1024)]
    final = load_checkpoint(out / "checkpoints" / names[-1], model)
    assert final.resume["num_timesteps"] == steps and final.training["steps"] == steps
    _, data = load_network(out / "model.pt", model)
    assert data.resume is None and data.arch["hidden"] == 16
    allocator = Allocator(model, checkpoint=str(out / "model.pt"))
    assert (
        0.0
        <= allocator.run(__import__("mrta").generate_scenario(20, 4, seed=5)).completion_rate
        <= 1.0
    )
    code = main(
        [
            "run",
            "--allocator",
            model,
            "--checkpoint",
            str(out),
            "--tasks",
            "20",
            "--robots",
            "4",
            "--json",
        ]
    )
    assert code == 0 and '"completion_rate"' in capsys.readouterr().out


def test_interrupt_then_resume_equals_an_uninterrupted_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    logs: list[str] = []
    whole = training.train(
        tiny_config("bigcam", tmp_path / "whole"), progress=False, log=logs.append
    )
    assert whole.steps == 384
    assert sorted(p.name for p in whole.checkpoints) == [
        training.CHECKPOINT_NAME.format(256),
        training.CHECKPOINT_NAME.format(384),
    ]

    calls = {"n": 0}
    original = TrainingEnv.step

    def interrupting(self, action):
        calls["n"] += 1
        if calls["n"] == 2 * 64 + 2 * 20:  # in the second rollout (2 envs x 64 steps each)
            raise KeyboardInterrupt
        return original(self, action)

    monkeypatch.setattr(TrainingEnv, "step", interrupting)
    part = training.train(
        tiny_config("bigcam", tmp_path / "split"), progress=False, log=logs.append
    )
    monkeypatch.setattr(TrainingEnv, "step", original)
    assert part.interrupted and part.steps == 128
    assert any("interrupted: saved" in line and "--resume" in line for line in logs)
    assert (tmp_path / "split" / "checkpoints" / training.CHECKPOINT_NAME.format(128)).is_file()
    with pytest.raises(ValueError, match="already holds a training run"):
        training.train(tiny_config("bigcam", tmp_path / "split"), progress=False)
    done = training.resume(tmp_path / "split", progress=False, log=logs.append)
    assert done.steps == 384 and not done.interrupted

    a = load_checkpoint(tmp_path / "whole" / "model.pt")
    b = load_checkpoint(tmp_path / "split" / "model.pt")
    for key in a.weights:
        assert torch.equal(a.weights[key], b.weights[key]), key
    ca = load_checkpoint(whole.checkpoints[-1])
    cb = load_checkpoint(done.checkpoints[-1])
    for key in ca.tensors:
        assert torch.equal(ca.tensors[key], cb.tensors[key]), key
    rows_a = training.read_curve(tmp_path / "whole" / "curve.csv")
    rows_b = training.read_curve(tmp_path / "split" / "curve.csv")
    same = ("timesteps", "episodes", "completion_mean", "policy_loss", "value_loss")
    assert [[r[k] for k in same] for r in rows_a] == [[r[k] for k in same] for r in rows_b]
    with pytest.raises(ValueError, match="must be larger"):
        training.resume(tmp_path / "split", progress=False)
    with pytest.raises(ValueError, match="not a training run"):
        training.resume(tmp_path, progress=False)


def test_config_errors_name_the_option(tmp_path: Path) -> None:
    for change, name in [
        ({"lr": -1.0}, "lr"),
        ({"n_envs": 0}, "n_envs"),
        ({"model": "gpt"}, "model"),
        ({"exploration": "x"}, "exploration"),
        ({"gamma": 1.5}, "gamma"),
        ({"n_envs": 10**6}, "n_envs: 1000000 must be at most 256"),
        ({"tasks": 10**7}, "tasks: 10000000 must be at most"),
        ({"arch": [1, 2]}, "arch"),
    ]:
        with pytest.raises(ValueError, match=name):
            tiny_config(change.pop("model", "capam"), tmp_path, **change).validate()
    assert main(["train", "--steps", "10", "--out", str(tmp_path / "x")]) == 2


@pytest.fixture(scope="module")
def expert_data():
    return collect_expert_states(30, 4, episodes=14, seed=11)


@pytest.mark.parametrize("cls", [CapAMNet, BiGCAMNet])
def test_warm_start_agrees_with_the_expert(cls: type, expert_data) -> None:
    # A tiny network fitted for seconds already agrees with BiG-MRTA on held-out episodes
    # far more often than a random feasible choice (stated level: 2x the random agreement
    # and at least 0.25; the full-size fit of `--init-from-expert` reaches ~0.6).
    torch.manual_seed(0)
    net = cls(hidden=32, heads=4)
    report = warm_start(net, expert_data, model=net.kind, epochs=6, lr=3e-3, seed=0)
    assert report["heldout_episodes"] == 3 and report["fit_states"] > 0
    assert report["agreement"] >= max(0.25, 2 * report["agreement_random"]), report
    assert 0 <= report["agreement_exact"] <= report["agreement"]


def test_sizes_read_from_config_json_are_bounded_before_allocating(tmp_path: Path) -> None:
    # A rollout buffer that could never fit is refused before the envs or buffers exist.
    with pytest.raises(ValueError, match=r"memory: .* needs about .* GiB .*refused before"):
        tiny_config("capam", tmp_path, steps=10**9, n_steps=10**9).validate()
    need = tiny_config("bigcam", tmp_path).memory_bytes()
    more = tiny_config("bigcam", tmp_path, init_from_expert=True).memory_bytes()
    assert 0 < need < more  # the expert's states count too


def test_resume_falls_back_to_the_previous_checkpoint_and_checks_config_json(
    tmp_path: Path,
) -> None:
    import json
    import shutil

    out = tmp_path / "run"
    done = training.train(
        tiny_config("capam", out, steps=256, checkpoint_every=128, milestones=()),
        progress=False,
        log=lambda s: None,
    )
    names = [p.name for p in done.checkpoints]
    assert names == [training.CHECKPOINT_NAME.format(s) for s in (128, 256)]

    # config.json asking for a huge network: refused before anything is built.
    hostile = tmp_path / "hostile"
    shutil.copytree(out, hostile)
    saved = json.loads((hostile / "config.json").read_text())
    saved["config"]["arch"]["hidden"] = 2**20
    (hostile / "config.json").write_text(json.dumps(saved))
    with pytest.raises(ValueError, match="hidden = 1048576 must be an integer from 1 to 4096"):
        training.resume(hostile, steps=384, progress=False, log=lambda s: None)

    # The latest checkpoint corrupt (cut short): resume says so and continues from the one
    # before, redoing its steps.
    latest = out / "checkpoints" / names[-1]
    latest.write_bytes(latest.read_bytes()[:1000])
    logs: list[str] = []
    resumed = training.resume(out, steps=384, progress=False, log=logs.append)
    assert resumed.steps == 384 and not resumed.interrupted
    assert any(f"cannot use {names[-1]}" in line for line in logs), logs
    assert any(f"falling back to the previous checkpoint {names[0]}" in line for line in logs)
    assert any("resuming" in line and "at step 128" in line for line in logs), logs
    assert load_checkpoint(latest).resume["num_timesteps"] == 256  # rewritten, readable again
    rows = training.read_curve(out / "curve.csv")
    assert [r["timesteps"] for r in rows] == [128, 256, 384]

    # Nothing usable at all: one error listing why each was refused.
    for path in (out / "checkpoints").glob("*.pt"):
        path.write_bytes(b"junk")
    with pytest.raises(ValueError, match=r"no usable checkpoint .*\(3 tried\)"):
        training.resume(out, steps=512, progress=False, log=lambda s: None)
