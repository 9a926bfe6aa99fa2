"""Named task sets: disjoint streams, prefixes, the published sets bit for bit, task streams."""

import hashlib

import numpy as np
import pytest

from tradyn_env.tasks import SPLITS, TaskStream, check_tuning_split, draw_tasks, make_tasks, parse_task_set, task_stream

# sha256 of the 150 tasks (start, goal, robot, layout) and calibration transitions of test/0 and
# tuning/0 as tradyn_agent.tasksets made them before the task sets moved to tradyn_env.
PUBLISHED = {
    "test": (2509945883, "ee300c3c2244157fa54358f310ee5d38702b69fc473f3b933eef67f2db4a3135"),
    "tuning": (2976687062, "70e5257778399d795745de74225d7d8254de15e34d29b0c08cfdeab3bdf62161"),
}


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


@pytest.mark.parametrize("split", sorted(PUBLISHED))
def test_the_published_sets_and_their_calibration_are_unchanged(split):
    ts = make_tasks(150, 0, split)
    h = hashlib.sha256()
    for task in ts.tasks:
        for part in (task.state, task.goal, task.robot.as_array(), np.int64(task.terrain_index)):
            h.update(np.ascontiguousarray(part).tobytes())
    for part in ts.calibration:
        assert part.dtype == np.float32
        h.update(np.ascontiguousarray(part).tobytes())
    assert (ts.env_seed, h.hexdigest()) == PUBLISHED[split]


def test_a_task_stream_draws_the_tasks_of_the_set_in_order():
    stream, tasks = TaskStream("tuning/4"), draw_tasks(130, 4, "tuning")
    assert stream.name == "tuning/4" and (stream.split, stream.seed) == ("tuning", 4)
    for i in (129, 0, 64, 63, 65):  # beyond one chunk first, then back
        a, b = stream[i], tasks[i]
        assert np.array_equal(a.state, b.state) and np.array_equal(a.goal, b.goal)
        assert a.robot == b.robot and a.terrain_index == b.terrain_index
    with pytest.raises(IndexError, match="-1"):
        stream[-1]


def test_task_set_names_are_parsed_and_bad_ones_refused():
    assert parse_task_set("test/0") == ("test", 0) and parse_task_set("tuning/12") == ("tuning", 12)
    for bad in ("test", "test/", "train/0", "test/-1", "test/1.5", "test/0/1", "/0"):
        with pytest.raises(ValueError, match="task_set must be"):
            parse_task_set(bad)
    with pytest.raises(TypeError, match="task_set must be a str"):
        parse_task_set(("test", 0))
