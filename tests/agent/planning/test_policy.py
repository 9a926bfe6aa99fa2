import gymnasium as gym
import numpy as np
import pytest
from conftest import TINY_PLANNER, perturbed, shipped

import tradyn_env
from tradyn_agent import MPCPolicy, OraclePolicy, collect_calibration


@pytest.fixture
def env():
    return gym.make("TerrainUnicycle-v0", terrain="test")


def test_predict_single_and_batched(env):
    policy = MPCPolicy.from_pretrained(env, preset=TINY_PLANNER)
    obs, _ = env.reset(seed=0)
    action, state = policy.predict(obs)
    assert action.shape == (2,) and action.dtype == np.float32 and state is None
    assert env.action_space.contains(action)
    model = shipped("tradyn")
    batched = MPCPolicy(model, tradyn_env.builtin_terrain(50), preset=TINY_PLANNER)
    acts, _ = batched.predict(np.stack([obs, obs, obs]), episode_start=np.ones(3, bool))
    assert acts.shape == (3, 2)


def test_bad_observations(env):
    policy = MPCPolicy.from_pretrained(env, preset=TINY_PLANNER)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        policy.predict(np.zeros(7))
    with pytest.raises(ValueError, match="non-finite"):
        policy.predict(np.full(10, np.nan))
    batched = MPCPolicy(shipped("tradyn"), tradyn_env.builtin_terrain(50), preset=TINY_PLANNER)
    with pytest.raises(ValueError, match="episode_start"):
        batched.predict(np.zeros((2, 10), np.float32), episode_start=[True])
    with pytest.raises(TypeError, match="TradynModel"):
        MPCPolicy("model", tradyn_env.builtin_terrain(0))


def test_a_policy_built_for_a_single_env_refuses_a_batch(env):
    obs, _ = env.reset(seed=0)
    batch = np.stack([obs, obs, obs])
    for policy in (
        MPCPolicy.from_pretrained(env, preset=TINY_PLANNER),
        OraclePolicy.from_env(env, preset=TINY_PLANNER),
    ):
        with pytest.raises(ValueError, match=r"built for a single env.*got shape \(3, 10\), a batch of 3"):
            policy.predict(batch)
        assert policy.predict(obs)[0].shape == (2,)
    with pytest.raises(ValueError, match=r"shape \(3, 10\)"):
        MPCPolicy.from_pretrained(env, preset=TINY_PLANNER).predicted_positions(batch, np.zeros((3, 4, 2)))
    goal_env = gym.make("TerrainUnicycleGoal-v0", terrain="test")
    goal_obs, _ = goal_env.reset(seed=0)
    stacked = {k: np.stack([v, v]) for k, v in goal_obs.items()}
    with pytest.raises(ValueError, match=r"observation\['observation'\] of shape \(2, 8\)"):
        MPCPolicy.from_pretrained(goal_env, preset=TINY_PLANNER).predict(stacked)
    venv = gym.make_vec("TerrainUnicycle-v0", num_envs=3, terrain="test")
    obs, _ = venv.reset(seed=0)
    assert MPCPolicy.from_pretrained(venv, preset=TINY_PLANNER).predict(obs)[0].shape == (3, 2)


def test_collect_calibration_restores_the_task(env):
    obs, _ = env.reset(seed=4)
    base = env.unwrapped
    start, goal, robot, terrain = base.state, base.goal, base.robot, base.terrain_index
    o, a, n = collect_calibration(env, 10, seed=1)
    assert o.shape == (10, 10) and a.shape == (10, 2) and n.shape == (10, 10)
    assert np.array_equal(o[1:], n[:-1]) and np.allclose(o[0], obs)
    assert np.array_equal(base.state, start) and np.array_equal(base.goal, goal)
    assert base.robot == robot and base.terrain_index == terrain and base.elapsed_steps == 0
    env.step([0.1, 0.0])
    with pytest.raises(ValueError, match="right after reset"):
        collect_calibration(env, 3)


def test_calibration_changes_the_belief_and_is_kept(env):
    policy = MPCPolicy.from_pretrained(env, preset=TINY_PLANNER, online_calibration=False)
    env.reset(seed=2)
    empty = policy.belief(np.array([0])) if policy._n else None
    policy.predict(env.unwrapped.last_obs)
    empty = policy.belief(np.array([0]))
    policy.calibrate(*collect_calibration(env, 10, seed=0))
    calibrated = policy.belief(np.array([0]))
    assert not np.allclose(empty.numpy(), calibrated.numpy())
    policy.predict(env.unwrapped.last_obs, episode_start=[True])
    assert np.allclose(policy.belief(np.array([0])).numpy(), calibrated.numpy())
    with pytest.raises(ValueError, match="calibration arrays"):
        policy.calibrate(np.zeros((3, 8)), np.zeros((4, 2)), np.zeros((3, 8)))
    with pytest.raises(ValueError) as err:  # the shapes as passed, not with the leading axis added inside
        policy.calibrate(np.zeros((10, 7)), np.zeros((10, 2)), np.zeros((10, 7)))
    assert str(err.value).endswith("got (10, 7), (10, 2), (10, 7)")


def test_online_calibration_collects_transitions(env):
    policy = MPCPolicy.from_pretrained(env, preset=TINY_PLANNER)
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        a, _ = policy.predict(obs)
        obs, *_ = env.step(a)
    policy.predict(obs)
    assert len(policy._online[0]) == 3
    env.reset(seed=2)
    policy.predict(env.unwrapped.last_obs)  # the env clock says a new episode began
    assert len(policy._online[0]) == 0


def test_uncalibrated_ignores_context(env):
    policy = MPCPolicy.from_pretrained(env, use_context=False, preset=TINY_PLANNER)
    env.reset(seed=0)
    policy.calibrate(*collect_calibration(env, 5))
    policy.predict(env.unwrapped.last_obs)
    m = policy.model
    empty = m.context_belief(np.zeros((1, 0, 8)), np.zeros((1, 0, 2)), np.zeros((1, 0, 8)))[0]
    assert np.allclose(policy.belief(np.array([0])).numpy(), empty.detach().numpy())


def test_oracle_reaches_the_goal():
    env = gym.make("TerrainUnicycle-v0", terrain="test")
    oracle = OraclePolicy.from_env(env)
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            a, _ = oracle.predict(obs)
            obs, _, term, trunc, info = env.step(a)
            done = term or trunc
        assert info["distance"] < 0.05


def test_oracle_on_vector_env():
    venv = gym.make_vec("TerrainUnicycle-v0", num_envs=3, terrain="test")
    oracle = OraclePolicy.from_env(venv, preset=TINY_PLANNER)
    obs, _ = venv.reset(seed=0)
    acts, _ = oracle.predict(obs)
    assert acts.shape == (3, 2)


def test_sb3_evaluate_policy(env):
    from stable_baselines3.common.evaluation import evaluate_policy

    policy = MPCPolicy.from_pretrained(env, preset=TINY_PLANNER)
    from stable_baselines3.common.monitor import Monitor

    mean, std = evaluate_policy(policy, Monitor(env), n_eval_episodes=1)
    assert np.isfinite(mean) and np.isfinite(std)


def test_plans_on_the_noisy_map_of_a_vector_env():
    venv = gym.make_vec("TerrainUnicycle-v0", num_envs=3, terrain="test", map_noise=0.1)
    obs, _ = venv.reset(seed=0)
    policy = MPCPolicy(shipped("tradyn"), lambda: venv.unwrapped.agent_terrains, preset=TINY_PLANNER)
    acts, _ = policy.predict(obs)
    assert acts.shape == (3, 2) and np.all(np.abs(acts) <= 1)
    # Every sub-env's own noisy map is in the model's lookup table (float maps: a row per pixel).
    assert policy._table.palette.shape[0] == sum(
        t.features.shape[0] * t.features.shape[1] for t in venv.unwrapped.agent_terrains
    )


def test_predicted_positions_follow_the_true_motion(env):
    policy = MPCPolicy.from_pretrained(env, preset=TINY_PLANNER, online_calibration=False)
    obs, _ = env.reset(seed=3)
    calibration = collect_calibration(env, n=10, seed=3)
    policy.calibrate(*calibration)
    start = env.unwrapped.state[:2].copy()
    actions = np.tile(np.array([0.6, 0.2], np.float32), (10, 1))
    pred = policy.predicted_positions(obs, actions)
    true = []
    for a in actions:
        env.step(a)
        true.append(env.unwrapped.state[:2].copy())
    true = np.array(true)
    assert pred.shape == (10, 2)
    assert np.linalg.norm(true[-1] - start) > 0.05  # the robot really moved
    assert np.linalg.norm(pred[-1] - true[-1]) < 0.05
    batch_policy = MPCPolicy(policy.model, env.unwrapped.agent_terrain, preset=TINY_PLANNER, online_calibration=False)
    batch_policy.calibrate(*calibration)
    batched = batch_policy.predicted_positions(np.stack([obs, obs]), np.stack([actions, 0 * actions]))
    assert batched.shape == (2, 10, 2)
    np.testing.assert_allclose(batched[0], pred, atol=1e-5)


def test_predicted_positions_reject_bad_actions(env):
    policy = MPCPolicy.from_pretrained(env, preset=TINY_PLANNER)
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        policy.predicted_positions(obs, np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        policy.predicted_positions(obs, np.full((5, 2), 2.0))
    with pytest.raises(ValueError, match="shape"):
        policy.predicted_positions(np.stack([obs, obs]), np.zeros((3, 5, 2)))


def test_ensemble_of_equal_members_plans_like_the_single_model(env):
    model = shipped("tradyn")
    obs, _ = env.reset(seed=4)
    calibration = collect_calibration(env, n=10, seed=4)
    actions, predictions = [], []
    for members in (model, [model, model]):
        policy = MPCPolicy(members, env.unwrapped.agent_terrain, preset=TINY_PLANNER, seed=1)
        policy.calibrate(*calibration)
        actions.append(policy.predict(obs, episode_start=[True])[0])
        predictions.append(policy.predicted_positions(obs, np.full((5, 2), 0.5, np.float32)))
    np.testing.assert_allclose(actions[0], actions[1], atol=1e-6)
    np.testing.assert_allclose(predictions[0], predictions[1], atol=1e-6)


def test_ensemble_prediction_is_the_members_mean(env):
    base = shipped("tradyn")
    members = [base, perturbed(base, seed=1), perturbed(base, seed=2)]
    obs, _ = env.reset(seed=0)
    policy = MPCPolicy(members, env.unwrapped.agent_terrain, preset=TINY_PLANNER)
    assert len(policy.models) == 3
    assert env.action_space.contains(policy.predict(obs)[0])
    # the members disagree, and the ensemble's prediction is their mean
    u = np.full((8, 2), 0.4, np.float32)
    each = [MPCPolicy(m, env.unwrapped.agent_terrain, preset=TINY_PLANNER).predicted_positions(obs, u) for m in members]
    assert np.ptp(np.stack(each)[:, -1], axis=0).max() > 1e-4
    np.testing.assert_allclose(policy.predicted_positions(obs, u), np.mean(each, axis=0), atol=1e-5)


def test_bad_ensembles(env):
    model = shipped("tradyn")
    env.reset(seed=0)
    with pytest.raises(TypeError, match="empty"):
        MPCPolicy([], env.unwrapped.agent_terrain)
    with pytest.raises(TypeError, match="str"):
        MPCPolicy([model, "tradyn"], env.unwrapped.agent_terrain)
    with pytest.raises(ValueError, match="terrain lookup"):
        MPCPolicy([model, shipped("tradyn-no-lookup")], env.unwrapped.agent_terrain)


def test_record_episode_gif_takes_a_policy_with_predict(tmp_path):
    from PIL import Image

    from tradyn_env.render import record_episode_gif

    env = gym.make("TerrainUnicycle-v0", terrain="test", render_mode="rgb_array", max_episode_steps=3)
    policy = MPCPolicy.from_pretrained(env, preset=TINY_PLANNER)
    info = record_episode_gif(env, policy, tmp_path / "mpc.gif", seed=0, fps=20)  # 20 fps keeps every frame
    assert "distance" in info and policy._t[0] == 3
    with Image.open(tmp_path / "mpc.gif") as gif:
        assert gif.n_frames == 4
    with pytest.raises(TypeError, match="predict"):
        record_episode_gif(env, "policy", tmp_path / "bad.gif")


def test_bf16_is_the_default_where_the_cpu_has_bf16_units(env, monkeypatch):
    for native in (True, False):
        monkeypatch.setattr("tradyn_agent.planning.policy.native_bf16_cpu", lambda native=native: native)
        assert MPCPolicy.from_pretrained(env).bf16 is native
        assert MPCPolicy.from_pretrained(env, bf16=False).bf16 is False
