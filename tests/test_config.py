import pytest

from beyond.config import ConfigError, load_config
from beyond.sim.config import EnvConfig, SensorConfig, TaskConfig

CONFIG = "configs/objectnav.yaml"


def test_yaml_defaults_match_the_challenge():
    c = load_config(EnvConfig, CONFIG)
    assert (c.sensor.width, c.sensor.height, c.sensor.hfov) == (640, 480, 79.0)
    assert c.task.max_steps == 500 and c.task.success_distance == 0.1
    assert c == EnvConfig()


def test_overrides_with_and_without_section_prefix():
    c = load_config(EnvConfig, CONFIG, ["env.sensor.width=128", "sensor.height=96", "task.max_steps=50"])
    assert (c.sensor.width, c.sensor.height, c.task.max_steps) == (128, 96, 50)


@pytest.mark.parametrize("override,message", [
    ("sensor.width=-5", "resolution"),
    ("sensor.hfov=180", "hfov"),
    ("sensor.hfov=0", "hfov"),
    ("sensor.colour=1", "unknown key"),
    ("sensor.width=abc", "integer"),
    ("episodes.categories=[spoon]", "unknown goal category"),
    ("episodes.split=holdout", "unknown split"),
    ("nonsense", "key=value"),
])
def test_invalid_values_are_named(override, message):
    with pytest.raises(ConfigError, match=message):
        load_config(EnvConfig, CONFIG, [override])


def test_direct_construction_validates():
    with pytest.raises(ValueError):
        SensorConfig(width=0)
    with pytest.raises(ValueError):
        TaskConfig(max_steps=0)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(EnvConfig, tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("env: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(EnvConfig, bad)
