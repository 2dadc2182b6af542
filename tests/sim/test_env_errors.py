"""Misuse of the environment gets an error that says what to do."""

import pytest

from beyond.sim.env import ObjectNavEnv
from beyond.sim.task import ObjectNavTask


def test_step_before_reset_says_call_reset_first(val_dataset, small_config):
    env = ObjectNavEnv(small_config, dataset=val_dataset)
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        env.step(1)
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        ObjectNavTask(small_config).step(1)


def test_a_finished_episode_says_it_is_over(val_dataset, small_config):
    env = ObjectNavEnv(small_config, dataset=val_dataset)
    env.reset()
    env.step(0)
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(1)


@pytest.mark.parametrize("options,match", [
    ({"episode": 3}, r"unknown reset option\(s\) \['episode'\]"),
    ({"episode_index": 0, "seed": 1}, r"unknown reset option\(s\) \['seed'\]"),
    ({"episode_index": 0, "episode_id": "0"}, "not both"),
])
def test_unknown_or_conflicting_reset_options_are_errors(val_dataset, small_config, options, match):
    env = ObjectNavEnv(small_config, dataset=val_dataset)
    with pytest.raises(ValueError, match=match):
        env.reset(options=options)


def test_known_reset_options_pick_the_episode(val_dataset, small_config):
    env = ObjectNavEnv(small_config, dataset=val_dataset)
    _, info = env.reset(options={"episode_index": 2})
    assert info["episode_id"] == val_dataset.episodes[2].episode_id
    _, info = env.reset(options={"episode_id": val_dataset.episodes[5].episode_id})
    assert info["episode_id"] == val_dataset.episodes[5].episode_id
