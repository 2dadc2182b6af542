import math

import pytest

from beyond.sim.assets import build_assets
from beyond.sim.builder import single_room_scene
from beyond.sim.config import EnvConfig, EpisodeConfig, SensorConfig
from beyond.sim.dataset import ObjectNavDataset, ObjectNavEpisode, goals_key
from beyond.sim.episodes import generate_dataset
from beyond.sim.geometry import yaw_to_quaternion
from beyond.sim.goals import category_goals

SMALL = SensorConfig(width=64, height=48)


@pytest.fixture(scope="session")
def val_dataset() -> ObjectNavDataset:
    """A small generated val dataset (2 scenes x 4 episodes)."""
    return generate_dataset(EpisodeConfig(split="val", num_scenes=2, episodes_per_scene=4), progress=False)


@pytest.fixture(scope="session")
def small_config() -> EnvConfig:
    return EnvConfig(sensor=SMALL)


@pytest.fixture(scope="session")
def open_room(tmp_path_factory):
    """A 12 m x 12 m empty room with a bed in one corner, saved where the env finds it, and a
    dataset builder for hand-placed episodes: make(start_xz, yaw) -> ObjectNavDataset."""
    scene = single_room_scene(12.0, 12.0, objects=[("bed", (0.2, 0.0, 0.2), (2.0, 0.55, 2.3))])
    scene_dir = tmp_path_factory.mktemp("scenes")
    scene.to_json(scene_dir / f"{scene.scene_id}.scene.json")
    goals = category_goals(build_assets(scene), "bed")

    def make(start_xz=(6.0, 6.0), yaw=0.0):
        ep = ObjectNavEpisode("0", scene.scene_id, (start_xz[0], 0.0, start_xz[1]), tuple(yaw_to_quaternion(yaw)), "bed")
        return ObjectNavDataset([ep], {goals_key(scene.scene_id, "bed"): goals})

    make.scene_dir = str(scene_dir)
    make.scene = scene
    return make


@pytest.fixture
def one_torch_thread():
    """Torch on one intra-op thread for the test, restored after it: on a small machine whose
    other cores are busy (parallel test runs), 2 OpenMP threads run the segmentation network
    ~30x slower than one."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def angle_close(a, b, tol=1e-4):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi) < tol
