"""Episode videos that say what they show: header text, titles, legend, agent marker, cards, demo."""

import imageio.v3 as iio
import numpy as np
import pytest

from beyond.eval.demo import write_demo
from beyond.eval.video import (AGENT, PANEL, TARGET, EpisodeFrames, EpisodeVideo, agent_map_image, frame_size,
                               running_means)
from beyond.sim.categories import NUM_CATEGORIES
from beyond.sim.config import EnvConfig, SensorConfig
from beyond.sim.env import ObjectNavEnv
from beyond.sim.topdown import category_colours
from beyond.sim.visualize import AGENT_COLOUR, AGENT_OUTLINE, TopDownCanvas

TINY = EnvConfig(sensor=SensorConfig(width=64, height=48, semantic=True))


@pytest.fixture(scope="module")
def env(val_dataset):
    return ObjectNavEnv(TINY, dataset=val_dataset)


def synthetic_state(target: int, size: int = 64):
    m = np.zeros((NUM_CATEGORIES + 4, size, size), dtype=np.uint8)
    m[0, 10, 5:60] = 1  # a wall
    m[1 + target, 40:44, 40:44] = 1  # the target
    m[1 + 5 if target != 5 else 1 + 6, 20:25, 20:25] = 1  # one other category
    m[NUM_CATEGORIES + 2, 32, 20:32] = 1  # trajectory
    return {"map": m, "agent_cell": (32, 32), "global_goal": (42, 42), "local_goal": (36, 36),
            "path": np.array([[33, 33], [34, 34], [35, 35]])}


def test_header_says_category_step_and_distance(env):
    obs, info = env.reset(options={"episode_index": 0})
    frames = EpisodeFrames(env)
    h = frames.layout.header
    a = frames.frame(obs, None, {**info, "num_steps": 3})
    b = frames.frame(obs, None, {**info, "num_steps": 47})
    assert a.shape == b.shape == frames.shape
    # the header has text (light pixels on its dark strip), and only the header changes with the step
    assert (a[:h].min(axis=2) > 180).sum() > 200 and (a[:h].max(axis=2) < 40).sum() > 0.5 * a[:h, :, 0].size
    assert not np.array_equal(a[:h], b[:h])
    assert np.array_equal(a[h:], b[h:])
    # every panel has a title bar with text in it
    L = frames.layout
    for y in (L.header, L.row2):
        bar = a[y:y + L.title]
        assert (bar.min(axis=2) > 180).sum() > 20 * 3
    # without an info dict the header follows the task: one step later, it changes
    c = frames.frame(obs)
    env.step(2)  # a turn: same place, new step count
    d = frames.frame(env.task.observations())
    assert not np.array_equal(c[:h], d[:h])


def test_layout_map_at_least_as_tall_as_the_camera(env):
    obs, _ = env.reset(options={"episode_index": 1})
    frames = EpisodeFrames(env)
    L = frames.layout
    assert L.map >= L.cam_h and L.map >= L.cam_w
    assert L.map_top + L.map == frames.height and L.side_l + L.map + L.side_r == frames.width
    img = frames.frame(obs)
    assert img.shape == (frames.height, frames.width, 3)
    assert img.shape[0] % 2 == 0 and img.shape[1] % 2 == 0 and img.shape[1] <= 1400
    assert img.shape[:2] == frame_size() == frame_size(PANEL)
    # the camera's RGB is in its panel, scaled up from 64 x 48 to the panel's size
    rgb = img[L.cam_top:L.cam_top + L.cam_h, :L.cam_w]
    k = L.cam_h // 48
    assert np.array_equal(rgb[::k, ::k][:48, :64], obs["rgb"])
    # a small sensor or a big one: the same frame size
    small = EpisodeFrames(env, height=120)
    assert small.frame(obs).shape == small.shape and small.shape[1] < frames.shape[1]


def test_agent_colour_is_far_from_every_category_colour():
    colours = category_colours().astype(float)
    for c in (AGENT, AGENT_COLOUR):
        assert np.linalg.norm(colours - np.array(c, float), axis=1).min() > 150
    assert np.linalg.norm(np.array(AGENT_OUTLINE, float) - np.array(AGENT, float)) > 300
    # the cell-resolution marks use it too: the agent map and the ground-truth floor plan
    img = agent_map_image(synthetic_state(2), target=2, crop=False)
    assert tuple(img[32, 32]) == AGENT and tuple(img[32, 35]) == AGENT_OUTLINE


def test_floor_plan_agent_is_black_in_white(env):
    env.reset(options={"episode_index": 2})
    canvas = TopDownCanvas(env.task.assets.scene)
    s = env.task.agent_state
    img = canvas.draw(s.position[0], s.position[2], s.yaw)
    r, c = canvas._cell(s.position[0], s.position[2])
    assert tuple(img[r, c]) == AGENT_COLOUR and tuple(img[r - 4, c - 4]) == AGENT_OUTLINE
    assert not np.all(img == (220, 30, 30), axis=2).any()  # the old red marker is gone
    plain = canvas.draw(s.position[0], s.position[2], s.yaw, agent=False)
    assert tuple(plain[r - 4, c - 4]) != AGENT_OUTLINE


def test_map_panel_legend_and_arrow(env):
    obs, info = env.reset(options={"episode_index": 0})
    frames = EpisodeFrames(env)
    L = frames.layout
    target = frames.target
    other = 5 if target != 5 else 6
    img = frames.frame(obs, synthetic_state(target), info)
    legend = img[L.map_top:, :L.side_l]
    colours = category_colours()
    has = lambda region, colour: np.all(region == colour, axis=2).sum()  # noqa: E731
    assert has(legend, TARGET) > 20  # the target's swatch in the target's map colour
    assert has(legend, colours[other]) > 20  # a category on the map: its own colour
    absent = [k for k in range(NUM_CATEGORIES) if k not in (target, other)]
    assert all(has(legend, colours[k]) == 0 for k in absent)  # the others greyed
    mp = img[L.map_top:, L.side_l:L.side_l + L.map]
    assert has(mp, AGENT) > 30 and has(mp, TARGET) > 0
    # on the floor plan, the legend dims only categories absent from the scene, and the target
    # keeps its own colour
    plan = frames.frame(obs, {"map": "not a map"}, info)  # a malformed debug state: the floor plan
    legend = plan[L.map_top:, :L.side_l]
    assert has(legend, colours[target]) > 20 and has(legend, TARGET) == 0
    assert not np.array_equal(plan[L.row2:L.map_top], img[L.row2:L.map_top])  # the map title changed


def test_video_cards_keep_one_size(env, tmp_path):
    path = tmp_path / "v.mp4"
    obs, info = env.reset(options={"episode_index": 0})
    video = EpisodeVideo(path, env, fps=3, title=True, episode_number=1, num_episodes=2)
    assert video.hold == 3
    video.add(obs, None, info)
    for a in (2, 2, 0):  # turn, turn, STOP
        obs, _, _, _, info = env.step(a)
        video.add(obs, None, info)
    first = video.end_episode(info)
    assert first == {"success": info["success"], "spl": info["spl"], "num_steps": 3}
    obs, info = env.reset(options={"episode_index": 1})
    video.start_episode(env, 2, 2)
    video.add(obs, synthetic_state(env.task.target), info)
    obs, _, _, _, info = env.step(0)
    video.add(obs, {}, info)
    video.end_episode(info)
    video.close()
    frames = iio.imread(path, index=None)
    assert len(frames) == video.count == 3 + 4 + 3 + 3 + 2 + 3
    assert len({f.shape for f in frames}) == 1 and frames[0].shape == video.frames.shape
    title, step0, last, end = frames[0], frames[3], frames[6], frames[7]
    assert title.std() < step0.std()  # a plain card, not a camera frame
    assert np.abs(end.astype(int) - last.astype(int)).mean() > 3  # the end card's result box
    # the second title card differs from the first (another episode)
    assert np.abs(frames[10].astype(int) - title.astype(int)).max() > 100
    assert running_means(video.results) == {"episodes": 2, "success": 0.0, "spl": 0.0}
    assert running_means([{"success": 1, "spl": 0.5}, {"success": 0, "spl": 0.0}])["spl"] == 0.25


def test_write_demo(val_dataset, tmp_path):
    out = tmp_path / "demo" / "d.mp4"
    cfg = EnvConfig(sensor=SensorConfig(width=64, height=48))
    res = write_demo(cfg, val_dataset, out, first_episode=1, num_episodes=1, fps=2, progress=False, height=120)
    (ep,) = res["episodes"]
    assert res["out"] == str(out) and set(ep) == {"episode_id", "object_category", "success", "spl", "num_steps"}
    assert ep["episode_id"] == val_dataset.episodes[1].episode_id and ep["success"] == 1.0
    frames = iio.imread(out, index=None)
    assert len(frames) == res["frames"] == 2 + ep["num_steps"] + 1 + 2
    assert len({f.shape for f in frames}) == 1


@pytest.mark.parametrize("first,num,message", [
    (0, 0, "--episodes must be >= 1, got 0"),
    (-1, 1, "--episode must be >= 0"),
    (7, 2, "the dataset has 8 episodes"),
])
def test_write_demo_rejects_bad_ranges(val_dataset, tmp_path, first, num, message):
    with pytest.raises(ValueError, match=message):
        write_demo(TINY, val_dataset, tmp_path / "x.mp4", first, num, 8, progress=False)
    assert not (tmp_path / "x.mp4").exists()


def test_policy_goals_fade_and_the_gaussian_is_drawn():
    from beyond.eval.video import GAUSSIAN, POLICY_GOAL

    state = synthetic_state(3)
    plain = agent_map_image(state, target=3, crop=False)
    state["goal_history"] = [(50, 10, 200), (50, 20, 0), ("bad",), (999, 999, 0)]  # malformed entries skipped
    state["gaussian"] = {"mean": (20, 50), "contour": [(15, 50), (20, 55), (25, 50), (20, 45)]}
    img = agent_map_image(state, target=3, crop=False)
    assert tuple(img[50, 20]) == POLICY_GOAL  # the newest decision at full strength
    old = img[50, 10].astype(int)
    assert tuple(old) != POLICY_GOAL and tuple(old) != tuple(plain[50, 10])  # an old one faded, still visible
    assert tuple(img[20, 50]) == GAUSSIAN and tuple(img[15, 50]) == GAUSSIAN and tuple(img[18, 53]) == GAUSSIAN
    assert tuple(plain[20, 50]) != GAUSSIAN
    state["gaussian"] = {"mean": "nowhere", "contour": 5}
    assert agent_map_image(state, target=3, crop=False) is not None  # a broken entry never stops a video


def test_a_learned_perception_shows_its_own_labels(env):
    obs, info = env.reset(options={"episode_index": 0})
    frames = EpisodeFrames(env)
    L = frames.layout
    h, w = obs["rgb"].shape[:2]
    labels = np.full((h, w), 4, dtype=np.int64)
    panel = lambda img: img[L.cam_top:L.cam_top + L.cam_h, 2 * L.cam_w:3 * L.cam_w]  # noqa: E731
    learned = frames.frame(obs, {"labels": labels, "labels_source": "learned"}, info)
    centre = panel(learned)[L.cam_h // 2, L.cam_w // 2]
    assert tuple(centre) == tuple(category_colours()[4])
    truth = frames.frame(obs, {"labels": labels, "labels_source": "ground truth"}, info)
    assert not np.array_equal(panel(truth), panel(learned))  # ground truth keeps the simulator's panel
    assert np.array_equal(panel(truth), panel(frames.frame(obs, None, info)))
