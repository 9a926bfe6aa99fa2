"""What RL libraries do with the envs: Gymnasium's vector info merge, NumpyToTorch, RecordVideo,
and the ``call`` / ``get_attr`` / ``set_attr`` of ``SyncVectorEnv``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from tradyn_env import ENV_ID, GOAL_ENV_ID


def assert_no_object_arrays(info, where=""):
    for key, value in info.items():
        if isinstance(value, dict):
            assert_no_object_arrays(value, f"{where}{key}.")
        elif key != "final_obs":  # an object array in Gymnasium's own layout
            assert isinstance(value, np.ndarray) and value.dtype != object, f"{where}{key}: {value!r}"


@pytest.mark.parametrize("env_id", [ENV_ID, GOAL_ENV_ID])
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_every_info_value_batches_into_a_typed_array_in_sync_vector_env(env_id, mode):
    sync = SyncVectorEnv(
        [lambda: gym.make(env_id, success_radius=0.3, terminate_on_success=True)] * 2, autoreset_mode=mode
    )
    _, info = sync.reset(seed=0)
    assert_no_object_arrays(info)
    assert info["is_success"].dtype == bool
    for _ in range(60):
        *_, info = sync.step(np.full((2, 2), 0.3))
        assert_no_object_arrays(info)
        if "final_info" in info:
            assert info["final_info"]["is_success"].dtype == bool


@pytest.mark.parametrize("mode", ["sync", "vector_entry_point"])
def test_numpy_to_torch_over_vector_envs(mode):
    torch = pytest.importorskip("torch")
    pytest.importorskip("array_api_compat")  # what gymnasium's array conversion needs
    from gymnasium.wrappers.vector import NumpyToTorch

    venv = NumpyToTorch(gym.make_vec(ENV_ID, 2, vectorization_mode=mode))
    obs, info = venv.reset(seed=0)
    assert isinstance(obs, torch.Tensor) and obs.shape == (2, 10)
    for _ in range(51):  # through an autoreset
        obs, reward, terminated, truncated, info = venv.step(torch.zeros(2, 2))
    for key in ("distance", "throttle_energy", "is_success", "friction"):
        assert isinstance(info[key], torch.Tensor), key
    assert info["is_success"].dtype == torch.bool and reward.dtype == torch.float64


def test_record_video_over_the_native_vector_env(tmp_path):
    pytest.importorskip("moviepy")
    from gymnasium.wrappers.vector import RecordVideo

    venv = gym.make_vec(ENV_ID, 2, vectorization_mode="vector_entry_point", render_mode="rgb_array", terrain=55)
    recorder = RecordVideo(venv, str(tmp_path), episode_trigger=lambda k: k == 0, video_length=5)
    recorder.reset(seed=0)
    for _ in range(6):
        recorder.step(np.zeros((2, 2)))
    recorder.close()
    assert list(tmp_path.glob("*.mp4"))


def test_call_get_attr_and_set_attr_as_sync_vector_env():
    native = gym.make_vec(ENV_ID, 3, vectorization_mode="vector_entry_point", render_mode="rgb_array")
    sync = gym.make_vec(ENV_ID, 3, vectorization_mode="sync", render_mode="rgb_array")
    native.reset(seed=4)
    sync.reset(seed=4)
    actions = np.random.default_rng(0).uniform(-1, 1, (3, 3, 2))
    for a in actions:
        native.step(a)
        sync.step(a)
    for name in ("state", "start", "goal", "robot", "terrain_index", "elapsed_steps", "task_index", "render"):
        got, want = native.call(name), sync.call(name)
        assert type(got) is tuple and len(got) == 3, name
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w, err_msg=name)
    assert native.get_attr("action_space") == sync.get_attr("action_space")
    assert native.get_attr("render_mode") == ("rgb_array",) * 3
    assert all(c.success_radius == 0.05 for c in native.get_attr("config"))
    native.set_attr("render_mode", None)
    assert native.render() is None and native.call("render") == (None, None, None)
    with pytest.raises(ValueError, match="equal values"):
        native.set_attr("render_mode", ["rgb_array", None, None])
    with pytest.raises(ValueError, match="reset\\(options"):
        native.set_attr("goal", [0.5, 0.5])
    with pytest.raises(AttributeError, match="'no_such'"):
        native.call("no_such")
    with pytest.raises(AttributeError, match="'reset'"):
        native.call("reset")


def test_both_vector_envs_name_vector_env_among_their_direct_bases():
    from gymnasium.vector import VectorEnv

    from tradyn_env.vector import TerrainUnicycleGoalVectorEnv, TerrainUnicycleVectorEnv

    for cls in (TerrainUnicycleVectorEnv, TerrainUnicycleGoalVectorEnv):
        assert VectorEnv in cls.__bases__  # what skrl's wrap_env inspects
    assert TerrainUnicycleGoalVectorEnv.__mro__[1] is TerrainUnicycleVectorEnv
