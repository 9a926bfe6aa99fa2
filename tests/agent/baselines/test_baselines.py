"""SB3 baselines: training with resume, the shared evaluation loop, the report and the CLI (tiny budgets).

conftest.py runs every test with one torch thread.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from stable_baselines3 import SAC  # noqa: E402

from tradyn_agent.baselines import (  # noqa: E402
    ALGOS,
    HYPERPARAMS,
    MARKER_END,
    MARKER_START,
    Agent,
    NormalizedPolicy,
    RandomPolicy,
    calibrate_on_reset,
    check_hyperparams,
    evaluate_agents,
    load_sb3_agents,
    mpc_agent,
    oracle_agent,
    planned_env_steps,
    register_cli,
    rollout_steps,
    run_name,
    train_baseline,
    write_report,
)
from tradyn_agent.baselines.cli import _beside_published  # noqa: E402
from tradyn_agent.evaluation.protocols import make_tasks  # noqa: E402
from tradyn_agent.planning.optimizer import PlannerConfig  # noqa: E402
from tradyn_env.stats import iqm  # noqa: E402

TINY = {"learning_starts": 50, "batch_size": 32, "buffer_size": 1000, "policy_kwargs": {"net_arch": [32, 32]}}
"""Small SAC settings so that a few hundred steps include gradient updates and stay fast."""
TINY_PLANNER = PlannerConfig(method="icem", population=16, elites=4, iterations=1)
METRICS = ("return", "success_rate", "energy", "final_distance", "decision_time_s")


@pytest.fixture(scope="module")
def tiny_sac(tmp_path_factory) -> Path:
    return train_baseline("sac", 200, 0, tmp_path_factory.mktemp("sac"), progress=False, hyperparams=TINY)


def _record(path: Path) -> dict:
    return json.loads(path.with_suffix(".json").read_text())


def _check_metrics(m: dict, episodes: int) -> None:
    assert 0.0 <= m["success_rate"] <= 1.0
    assert 0.0 <= m["energy"] <= 50.0  # at most 50 steps of |u_throttle| = 1
    assert 0.0 <= m["final_distance"] <= math.sqrt(2)
    assert 0.0 < m["decision_time_s"] < 10.0
    assert m["episodes"] == episodes and m["env_steps"] == 50 * episodes
    assert all(len(v) == episodes for v in m["per_episode"].values())


# -- training ---------------------------------------------------------------------------------------


def test_train_writes_model_and_record(tiny_sac):
    assert tiny_sac.name == "sac_seed0.zip" and tiny_sac.is_file()
    assert tiny_sac.stem == run_name("sac", 0)  # the name the sweep's jobs and evaluate_run look up
    record = _record(tiny_sac)
    assert record["status"] == "done" and record["env_steps"] == 200 and record["wall_time_s"] > 0
    assert record["hyperparameters"] == {**HYPERPARAMS["sac"], **TINY}
    assert record["env_id"] == "TerrainUnicycle-v0" and record["env_kwargs"] == {
        "terrain": "train",
        "reward_mode": "terminal",
    }
    assert SAC.load(tiny_sac).num_timesteps == 200
    assert (tiny_sac.parent / "sac_seed0_env0.monitor.csv").is_file()


def test_resume_continues_from_the_newest_checkpoint(tmp_path):
    path = train_baseline("sac", 200, 1, tmp_path, progress=False, checkpoint_every=100, hyperparams=TINY)
    assert {p.name for p in tmp_path.glob("*_steps.zip")} == {"sac_seed1_100_steps.zip", "sac_seed1_200_steps.zip"}
    first = _record(path)
    # a finished run of the same budget is returned as is
    assert train_baseline("sac", 200, 1, tmp_path, progress=False, checkpoint_every=100, hyperparams=TINY) == path
    assert _record(path) == first
    train_baseline("sac", 300, 1, tmp_path, progress=False, checkpoint_every=100, hyperparams=TINY)
    record = _record(path)
    assert record["env_steps"] == 300 and record["wall_time_s"] > first["wall_time_s"]
    model = SAC.load(path)
    assert model.num_timesteps == 300
    model.load_replay_buffer(tmp_path / "sac_seed1_replay_buffer.pkl")
    assert model.replay_buffer.size() == 300  # the buffer was carried over, not refilled from scratch
    assert [p.name for p in tmp_path.glob("*replay_buffer*")] == ["sac_seed1_replay_buffer.pkl"]
    rows = (tmp_path / "sac_seed1_env0.monitor.csv").read_text().splitlines()[2:]
    assert len(rows) == 6  # 300 steps of 50-step episodes, appended across both runs


def test_interrupted_training_checkpoints_and_resumes(tmp_path, monkeypatch):
    from tradyn_agent.infra.interrupts import JobInterrupted
    from tradyn_env.env import TerrainUnicycleEnv

    step, calls = TerrainUnicycleEnv.step, []

    def step_then_sigterm(self, action):
        calls.append(1)
        if len(calls) == 120:
            os.kill(os.getpid(), signal.SIGTERM)
        return step(self, action)

    monkeypatch.setattr(TerrainUnicycleEnv, "step", step_then_sigterm)
    with pytest.raises(JobInterrupted) as exc:
        train_baseline("sac", 300, 0, tmp_path, progress=False, checkpoint_every=1000, hyperparams=TINY)
    assert exc.value.exit_code == 143 and "sac_seed0 stopped at 120 of 300 env steps" in exc.value.message
    assert SAC.load(tmp_path / "sac_seed0_120_steps.zip").num_timesteps == 120
    assert (tmp_path / "sac_seed0_replay_buffer_120_steps.pkl").is_file()
    monkeypatch.setattr(TerrainUnicycleEnv, "step", step)
    path = train_baseline("sac", 300, 0, tmp_path, progress=False, checkpoint_every=1000, hyperparams=TINY)
    model = SAC.load(path)
    model.load_replay_buffer(tmp_path / "sac_seed0_replay_buffer.pkl")
    assert model.num_timesteps == 300 and model.replay_buffer.size() == 300


def test_budgets_round_up_to_whole_rollouts():
    assert rollout_steps("ppo") == 128 * 16 and rollout_steps("sac") == 1
    assert planned_env_steps("ppo", 3000) == 4096
    assert planned_env_steps("ppo", 5000, start_steps=4096) == 4096 + 2048
    assert planned_env_steps("sac", 3000) == 3000 and planned_env_steps("ppo", 10, start_steps=20) == 20


def test_cli_announces_a_rounded_budget(tmp_path, capsys, monkeypatch):
    import tradyn_agent.baselines.cli as baselines_cli

    monkeypatch.setattr(baselines_cli, "train_baseline", lambda *a, **k: tmp_path / "ppo_seed0.zip")
    args = _parser().parse_args(["baselines", "train", "--algo", "ppo", "--timesteps", "3000", "--out", str(tmp_path)])
    args.func(args)
    assert (
        "ppo collects 2,048 env steps per rollout: training runs from 0 to 4,096 env steps" in capsys.readouterr().out
    )


def test_resume_refuses_other_hyperparameters(tmp_path):
    train_baseline("sac", 100, 0, tmp_path, progress=False, hyperparams=TINY)
    with pytest.raises(ValueError, match="learning_rate"):
        train_baseline("sac", 200, 0, tmp_path, progress=False, hyperparams={**TINY, "learning_rate": 3e-4})


def test_resume_refuses_another_reward(tmp_path):
    train_baseline("sac", 100, 0, tmp_path, progress=False, hyperparams=TINY)
    with pytest.raises(ValueError, match="reward_mode"):
        train_baseline("sac", 200, 0, tmp_path, progress=False, hyperparams=TINY, reward_mode="distance")


def test_hyperparams_are_checked_before_training(tmp_path):
    with pytest.raises(ValueError, match=r"\['learning_startz'\].*SAC"):
        train_baseline("sac", 100, 0, tmp_path, hyperparams={"learning_startz": 10})
    with pytest.raises(ValueError, match="'pink'"):
        check_hyperparams("td3", {"noise_type": "pink", "noise_std": 0.1})
    with pytest.raises(ValueError, match="needs noise_std"):
        check_hyperparams("td3", {"noise_type": "normal"})
    with pytest.raises(ValueError, match="'swish'"):
        check_hyperparams("sac", {"policy_kwargs": {"activation_fn": "swish"}})
    with pytest.raises(ValueError, match="n_envs"):
        check_hyperparams("ppo", {"n_envs": 0})
    with pytest.raises(ValueError, match=r"\['norm_ob'\]"):
        check_hyperparams("ppo", {"normalize": {"norm_ob": True}})
    with pytest.raises(ValueError, match="copy_info_dict"):
        check_hyperparams("sac-her", {**HYPERPARAMS["sac-her"], "replay_buffer_kwargs": {"n_sampled_goal": 2}})
    with pytest.raises(ValueError, match="reward_mode"):
        train_baseline("sac", 100, 0, tmp_path, reward_mode="sparse")
    assert not list(tmp_path.iterdir())


def test_ppo_under_vecnormalize_trains_resumes_and_evaluates_normalised(tmp_path):
    params = {"n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 1, "use_sde": False}
    params |= {"normalize": {"norm_obs": True, "norm_reward": True}, "policy_kwargs": {"activation_fn": "relu"}}
    train_baseline("ppo", 128, 0, tmp_path, progress=False, checkpoint_every=128, hyperparams=params)
    path = train_baseline("ppo", 256, 0, tmp_path, progress=False, checkpoint_every=128, hyperparams=params)
    assert _record(path)["env_steps"] == 256
    stats = tmp_path / "ppo_seed0_vecnormalize.pkl"
    assert stats.is_file() and (tmp_path / "ppo_seed0_vecnormalize_128_steps.pkl").is_file()
    policy = load_sb3_agents(tmp_path)["ppo_seed0"].make(gym.make("TerrainUnicycle-v0"))
    assert isinstance(policy, NormalizedPolicy)
    assert policy.model.policy.activation_fn is torch.nn.ReLU
    obs = np.linspace(0.0, 1.0, 10, dtype=np.float32)
    norm = policy.normalizer
    assert norm.obs_rms.count > 256  # statistics of both training runs (resumed from the checkpoint)
    expected, _ = policy.model.predict(
        np.clip((obs - norm.obs_rms.mean) / np.sqrt(norm.obs_rms.var + norm.epsilon), -10, 10), deterministic=True
    )
    assert np.allclose(policy.predict(obs)[0], expected, atol=1e-6)
    _check_metrics(evaluate_agents({"ppo": load_sb3_agents(tmp_path)["ppo_seed0"]}, 1)["ppo"], 1)


def test_return_is_the_terminal_objective():
    """The scored return is the env's: 25 (d_0 - d_T) - 0.5 sum u^2 under the terminal default."""
    space = gym.make("TerrainUnicycle-v0").action_space
    m = evaluate_agents({"random": RandomPolicy(space, 0)}, 3, seed=2)["random"]
    assert m["reward_mode"] == "terminal"
    tasks = make_tasks(3, 2, "test").tasks
    start = np.array([np.hypot(*(t.state[:2] - t.goal)) for t in tasks])
    ep = m["per_episode"]
    expected = 25.0 * (start - np.array(ep["final_distance"])) - 0.5 * np.array(ep["energy"])
    assert np.allclose(ep["return"], expected, rtol=1e-5, atol=1e-5)
    assert m["return"] == pytest.approx(np.mean(expected), rel=1e-5)
    other = evaluate_agents({"random": RandomPolicy(space, 0)}, 3, seed=2, reward_mode="distance")["random"]
    assert other["per_episode"]["final_distance"] == ep["final_distance"] and other["return"] < 0
    with pytest.raises(ValueError, match="'sparse'"):
        evaluate_agents({"random": RandomPolicy(space, 0)}, 1, reward_mode="sparse")


def test_progress_bar_falls_back_without_rich(tmp_path, monkeypatch):
    import stable_baselines3.common.callbacks as callbacks

    def missing_rich():
        raise ImportError("You must install tqdm and rich")

    monkeypatch.setattr(callbacks, "ProgressBarCallback", missing_rich)
    with pytest.warns(UserWarning, match="rich"):
        path = train_baseline("sac", 60, 0, tmp_path, progress=True, hyperparams=TINY)
    assert _record(path)["env_steps"] == 60


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match=r"'dqn'.*'sac', 'ppo', 'td3', 'sac-her'"):
        train_baseline("dqn", 100, 0, tmp_path)
    with pytest.raises(ValueError, match="total_timesteps"):
        train_baseline("sac", 0, 0, tmp_path)
    with pytest.raises(ValueError, match="checkpoint_every"):
        train_baseline("sac", 100, 0, tmp_path, checkpoint_every=-5)
    with pytest.raises(TypeError, match="JSON"):
        train_baseline("sac", 100, 0, tmp_path, hyperparams={"policy_kwargs": {"activation_fn": torch.nn.Tanh}})
    assert not list(tmp_path.iterdir())


def test_hyperparams_cover_all_algorithms():
    assert ALGOS == ("sac", "ppo", "td3", "sac-her")
    assert HYPERPARAMS["sac-her"]["policy"] == "MultiInputPolicy"
    assert HYPERPARAMS["sac-her"]["replay_buffer_class"] == "HerReplayBuffer"
    json.dumps(HYPERPARAMS)  # recorded as JSON


@pytest.mark.parametrize("name", ["sac", "sac_her", "td3", "ppo"])
def test_zoo_files_match_hyperparams(name):
    yaml = pytest.importorskip("yaml")
    path = Path(__file__).parents[3] / "tradyn_agent" / "zoo_hyperparams" / f"{name}.yml"
    env_id = "TerrainUnicycleGoal-v0" if name == "sac_her" else "TerrainUnicycle-v0"
    entry = yaml.safe_load(path.read_text())[env_id]
    entry.pop("n_timesteps")
    for key in ("policy_kwargs", "replay_buffer_kwargs", "normalize"):  # rl-zoo3 evaluates these strings
        if isinstance(entry.get(key), str):
            entry[key] = eval(entry[key], {"__builtins__": {}, "dict": dict, "nn": torch.nn})
    activation = entry.get("policy_kwargs", {}).get("activation_fn")
    if activation is not None:  # HYPERPARAMS names it (JSON); rl-zoo3's file gives the class
        names = {torch.nn.Tanh: "tanh", torch.nn.ReLU: "relu", torch.nn.ELU: "elu", torch.nn.LeakyReLU: "leaky_relu"}
        entry["policy_kwargs"]["activation_fn"] = names[activation]
    assert entry == HYPERPARAMS[name.replace("_", "-")]


@pytest.mark.parametrize("algo", ALGOS)
def test_zoo_files_are_written_by_zoo_config(algo):
    from tradyn_agent.baselines.tuning import zoo_config

    path = Path(__file__).parents[3] / "tradyn_agent" / "zoo_hyperparams" / f"{algo.replace('-', '_')}.yml"
    text = path.read_text()
    body = "\n".join(line for line in text.splitlines() if not line.startswith("#"))
    budget = 3_000_000 if algo == "ppo" else 100_000
    generated = zoo_config(algo, {}, budget, "x")
    assert body.strip() == "\n".join(generated.splitlines()[1:]).strip()


# -- evaluation -------------------------------------------------------------------------------------


def test_random_policy_contract():
    space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    policy = RandomPolicy(space, seed=3)
    action, state = policy.predict(np.zeros(10, np.float32), state="s")
    assert action.shape == (2,) and action.dtype == np.float32 and state == "s"
    batch, _ = policy.predict(np.zeros((4, 10)), episode_start=np.ones(4, bool))
    assert batch.shape == (4, 2) and np.all(np.abs(batch) <= 1)
    assert policy.predict({"observation": np.zeros((3, 8)), "desired_goal": np.zeros((3, 2))})[0].shape == (3, 2)
    assert np.array_equal(RandomPolicy(space, 3).predict(np.zeros(10))[0], action)
    with pytest.raises(TypeError, match="Box"):
        RandomPolicy(gym.spaces.Discrete(3))
    with pytest.raises(ValueError, match="bounded"):
        RandomPolicy(gym.spaces.Box(-np.inf, np.inf, (2,)))


def test_evaluate_random_and_sac(tiny_sac):
    space = gym.make("TerrainUnicycle-v0").action_space
    results = evaluate_agents({"random": RandomPolicy(space, 0), "sac": SAC.load(tiny_sac)}, 2, seed=5)
    assert list(results) == ["random", "sac"]
    for m in results.values():
        _check_metrics(m, 2)
    assert results["random"]["energy"] > 1.0  # E[u^2] = 1/3 over 50 steps
    again = evaluate_agents({"random": RandomPolicy(space, 0)}, 2, seed=5)["random"]
    assert again["per_episode"] == results["random"]["per_episode"]


def test_goal_conditioned_agents_get_the_same_tasks(tmp_path):
    path = train_baseline("sac-her", 100, 0, tmp_path, progress=False, hyperparams=TINY)
    agents = load_sb3_agents(tmp_path)
    assert list(agents) == ["sac-her_seed0"] and agents["sac-her_seed0"].goal_conditioned
    assert agents["sac-her_seed0"].train_env_steps == 100
    seen = {}

    def spy(goal_conditioned):
        def on_reset(policy, env, calibration):
            seen.setdefault(goal_conditioned, []).append((calibration[0], env.unwrapped.goal, env.unwrapped.start))

        return on_reset

    her = agents["sac-her_seed0"]
    her.on_reset = spy(True)
    flat = Agent(make=lambda env: RandomPolicy(env.action_space, 0), on_reset=spy(False))
    results = evaluate_agents({"her": her, "random": flat}, 2, seed=7)
    for (s1, g1, x1), (s2, g2, x2) in zip(seen[True], seen[False], strict=True):
        assert np.array_equal(s1, s2) and np.array_equal(g1, g2) and np.array_equal(x1, x2)
    tasks = make_tasks(2, seed=7).tasks  # the planning evaluation's task set test/7
    for (_, goal, start), task in zip(seen[True], tasks, strict=True):
        assert np.array_equal(goal, task.goal) and np.array_equal(start, task.state)
    _check_metrics(results["her"], 2)
    assert results["her"]["train_env_steps"] == 100 and path.is_file()


def test_evaluate_runs_the_mpc_agents():
    calibrated = mpc_agent(calibrate=True, preset=TINY_PLANNER)
    calls = []

    def counting_hook(policy, env, calibration):
        calibrate_on_reset(policy, env, calibration)
        calls.append(policy._calibration[0].shape)

    calibrated.on_reset = counting_hook
    agents = {
        "mpc+C": calibrated,
        "mpc-C": mpc_agent(calibrate=False, preset=TINY_PLANNER),
        "oracle": oracle_agent(preset=TINY_PLANNER),
    }
    results = evaluate_agents(agents, 1, seed=0)
    assert calls == [(1, 10, 8)]
    for m in results.values():
        _check_metrics(m, 1)
        assert m["train_env_steps"] is None


def test_evaluate_takes_a_plain_callable():
    def forward(obs):
        return np.array([0.3, 0.0], dtype=np.float32)

    class Forward:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return forward(observation), state

    results = evaluate_agents({"callable": forward, "predict": Forward()}, 2)
    assert results["callable"]["per_episode"] == results["predict"]["per_episode"]


def test_model_files_it_does_not_take_are_named_in_a_warning(tiny_sac, tmp_path):
    for name in ("sac_seed0.zip", "sac_seed0_100_steps.zip", "my_model.zip", "ppo-seed1.zip"):
        (tmp_path / name).write_bytes(tiny_sac.read_bytes())
    with pytest.warns(UserWarning) as caught:
        agents = load_sb3_agents(tmp_path)
    assert list(agents) == ["sac_seed0"]
    named = sorted(Path(str(w.message).split(" is not evaluated")[0]).name for w in caught)
    assert named == ["my_model.zip", "ppo-seed1.zip"]  # the checkpoint is skipped silently


def test_rows_beside_the_published_table(capsys):
    rng = np.random.default_rng(0)
    per_episode = {
        "success": (rng.random(150) < 0.9).tolist(),
        "energy": rng.uniform(0.5, 2, 150).tolist(),
        "return": rng.uniform(8, 10, 150).tolist(),
    }
    results = {"sac_seed7": {"per_episode": per_episode, "decision_time_s": 4e-4}}
    args = argparse.Namespace(split="test", seed=0, episodes=150, reward_mode="terminal")
    table = _beside_published(results, args)
    (row,) = [line for line in table.splitlines() if line.startswith("| **sac_seed7**")]
    assert f"| {100 * np.mean(per_episode['success']):.1f} % [" in row and "| 0.40 ms |" in row
    assert f"| 0.40 ms | {iqm([per_episode['return']]):.2f} [" in row  # the return IQM first
    assert "| MPC +T+C |" in table and "one run each on the same 150 tasks" in table
    assert _beside_published(results, argparse.Namespace(split="test", seed=0, episodes=50)) is None
    assert "--episodes 150" in capsys.readouterr().out
    assert (
        _beside_published(results, argparse.Namespace(split="test", seed=0, episodes=150, reward_mode="distance"))
        is None
    )
    assert "--reward-mode terminal" in capsys.readouterr().out


def test_evaluate_rejects_bad_agents():
    with pytest.raises(ValueError, match="non-empty"):
        evaluate_agents({}, 1, 0)
    with pytest.raises(TypeError, match="'thing'.*predict"):
        evaluate_agents({"thing": object()}, 1, 0)
    with pytest.raises(ValueError, match="n_episodes"):
        evaluate_agents({"r": RandomPolicy(gym.spaces.Box(-1, 1, (2,)))}, 0, 0)
    with pytest.raises(ValueError, match="does not exist"):
        load_sb3_agents("/nonexistent/agents")


# -- report -----------------------------------------------------------------------------------------


def _fake_results() -> dict:
    base = {"episodes": 3, "seed": 0, "per_episode": {}}
    return {
        "sac_seed0": {
            **base,
            "return": 8.125,
            "success_rate": 2 / 3,
            "energy": 4.25,
            "final_distance": 0.031,
            "decision_time_s": 4e-4,
        }
        | {"train_env_steps": 30000, "train_wall_time_s": 600.0},
        "random": {
            **base,
            "return": -3.5,
            "success_rate": 0.0,
            "energy": 16.7,
            "final_distance": 0.4,
            "decision_time_s": 1e-5,
        }
        | {"train_env_steps": None, "train_wall_time_s": None},
    }


def test_write_report_creates_and_replaces_the_block(tmp_path):
    md = tmp_path / "docs" / "benchmarks.md"
    path, png = write_report(_fake_results(), md)
    assert path == md and png == tmp_path / "docs" / "img" / "benchmarks-baselines.png" and png.stat().st_size > 0
    text = md.read_text()
    assert text.startswith("# Benchmarks") and text.count(MARKER_START) == 1 and text.count(MARKER_END) == 1
    assert "| sac_seed0 | 8.125 | 66.7 % | 4.25 | 3.1 cm | 30,000 | 10.0 min | 0.40 ms |" in text
    assert "| random | -3.500 | 0.0 % | 16.70 | 40.0 cm | - | - | 0.01 ms |" in text
    assert "![baselines vs MPC](img/benchmarks-baselines.png)" in text

    md.write_text("# Title\n\nintro\n\n" + MARKER_START + "\nold\n" + MARKER_END + "\n\n## After\n")
    results = _fake_results()
    del results["random"]
    write_report(results, md)
    text = md.read_text()
    assert text.startswith("# Title\n\nintro\n\n" + MARKER_START) and text.endswith(MARKER_END + "\n\n## After\n")
    assert "old" not in text and "| random |" not in text and "| sac_seed0 |" in text


def test_write_report_rejects_bad_input(tmp_path):
    with pytest.raises(ValueError, match="non-empty"):
        write_report({}, tmp_path / "b.md")
    with pytest.raises(ValueError, match="'x'.*energy"):
        write_report({"x": {"success_rate": 0.0}}, tmp_path / "b.md")
    (tmp_path / "c.md").write_text(MARKER_END + "\n" + MARKER_START + "\n")
    with pytest.raises(ValueError, match="markers"):
        write_report(_fake_results(), tmp_path / "c.md")


# -- CLI ----------------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tradyn")
    register_cli(parser.add_subparsers(dest="command", required=True))
    return parser


def test_cli_train_and_evaluate(tmp_path, capsys):
    parser = _parser()
    args = parser.parse_args(
        ["baselines", "train", "--algo", "sac", "--timesteps", "100", "--out", str(tmp_path), "--quiet"]
    )
    args.func(args)
    assert (tmp_path / "sac_seed0.zip").is_file() and "100 env steps" in capsys.readouterr().out
    args.func(args)
    assert f"nothing left to do: sac_seed0 in {tmp_path} is at 100 env steps" in capsys.readouterr().out
    md = tmp_path / "docs" / "benchmarks.md"
    raw = tmp_path / "results.json"
    args = parser.parse_args(
        ["baselines", "evaluate", "--agents-dir", str(tmp_path), "--episodes", "1", "--no-mpc"]
        + ["--out-md", str(md), "--out-json", str(raw)]
    )
    args.func(args)
    saved = json.loads(raw.read_text())
    assert set(saved) == {"sac_seed0", "random", "provenance"}
    prov = saved["provenance"]
    assert prov["tasks"] == {"split": "test", "seed": 0, "n_tasks": 1} and prov["tradyn_version"]
    assert [m["name"] for m in prov["models"]["sb3"]] == ["sac_seed0"] and len(prov["models"]["sb3"][0]["sha256"]) == 64
    assert "| sac_seed0 |" in md.read_text() and "| random |" in md.read_text()
    printed = capsys.readouterr().out
    assert "success @5 cm [%]" in printed and "sac_seed0" in printed


def test_cli_evaluate_writes_under_out_not_docs(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    parser = _parser()
    args = parser.parse_args(["baselines", "evaluate", "--agents-dir", str(tmp_path), "--episodes", "1", "--no-mpc"])
    args.func(args)
    out = tmp_path / "results" / "baselines"
    assert (out / "benchmarks.md").is_file() and (out / "baselines.json").is_file()
    assert (out / "img" / "benchmarks-baselines.png").is_file()
    assert not (tmp_path / "docs").exists()


def test_cli_rejects_bad_values(tmp_path, capsys):
    parser = _parser()
    with pytest.raises(SystemExit):
        parser.parse_args(["baselines", "train", "--algo", "dqn"])
    assert "invalid choice: 'dqn'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parser.parse_args(["baselines", "evaluate", "--episodes", "0"])
    assert "got 0" in capsys.readouterr().err
    args = parser.parse_args(["baselines", "evaluate", "--agents-dir", str(tmp_path / "missing"), "--no-mpc"])
    with pytest.raises(ValueError, match="missing"):
        args.func(args)
