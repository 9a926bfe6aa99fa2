import numpy as np
import pytest

from tradyn_agent.evaluation import make_tasks
from tradyn_agent.tasksets import SPLITS, check_tuning_split, draw_tasks, task_stream


def _keys(tasks):
    """A hashable identity per task: start state, goal, robot and terrain."""
    return {
        (*t.state.tolist(), *t.goal.tolist(), t.robot.mass, t.robot.k_throttle, t.robot.k_steer, t.terrain_index)
        for t in tasks
    }


def test_tuning_sets_share_no_task_with_the_test_set():
    test = _keys(draw_tasks(150, seed=0, split="test"))
    assert len(test) == 150
    for seed in range(20):
        assert not test & _keys(draw_tasks(150, seed=seed, split="tuning")), seed


def test_sets_of_one_split_with_different_seeds_are_disjoint():
    for split in SPLITS:
        seen: set = set()
        for seed in range(10):
            keys = _keys(draw_tasks(150, seed=seed, split=split))
            assert len(keys) == 150 and not seen & keys, (split, seed)
            seen |= keys


def test_a_smaller_set_is_the_start_of_a_larger_one():
    small, large = draw_tasks(40, 3, "tuning"), draw_tasks(150, 3, "tuning")
    for a, b in zip(small, large, strict=False):
        assert np.array_equal(a.state, b.state) and np.array_equal(a.goal, b.goal) and a.robot == b.robot


def test_task_set_is_reproducible_and_follows_the_protocol():
    ts = make_tasks(6, seed=2, split="tuning")
    assert ts.name == "tuning/2" and ts.describe() == {"split": "tuning", "seed": 2, "n_tasks": 6}
    for t in ts.tasks:
        assert 50 <= t.terrain_index < 100 and t.state[2] == 0
        assert np.all((t.goal >= 0.1) & (t.goal < 0.9)) and np.all((t.state[:2] >= 0.1) & (t.state[:2] < 0.9))
        assert 1 <= t.robot.mass <= 4 and 500 <= t.robot.k_throttle <= 1000
    again = make_tasks(6, seed=2, split="tuning")
    for a, b in zip(ts.calibration, again.calibration, strict=True):
        np.testing.assert_array_equal(a, b)
    other = make_tasks(6, seed=2, split="test")
    assert not np.array_equal(other.calibration[1], ts.calibration[1])  # own calibration noise too
    sub = ts.subset([1, 3])
    assert [t.terrain_index for t in sub.tasks] == [ts.tasks[1].terrain_index, ts.tasks[3].terrain_index]
    np.testing.assert_array_equal(sub.calibration[0], ts.calibration[0][[1, 3]])


def test_streams_differ_by_split_seed_and_purpose():
    states = {
        tuple(task_stream(split, seed, purpose).generate_state(2))
        for split in SPLITS
        for seed in (0, 1)
        for purpose in ("tasks", "calibration", "env", "prediction")
    }
    assert len(states) == 16


def test_bad_task_sets_are_refused():
    with pytest.raises(ValueError, match="'train'"):
        make_tasks(3, split="train")
    with pytest.raises(TypeError, match="split"):
        make_tasks(3, split=1)
    with pytest.raises(ValueError, match="-1"):
        make_tasks(3, seed=-1)
    with pytest.raises(TypeError, match="1.5"):
        make_tasks(3, seed=1.5)
    with pytest.raises(ValueError, match="n_tasks"):
        make_tasks(0)
    with pytest.raises(ValueError, match="held out"):
        check_tuning_split("test")
    assert check_tuning_split("tuning") == "tuning"
