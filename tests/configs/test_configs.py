from dataclasses import dataclass, field
from typing import Literal

import pytest
import yaml

import configs
from configs import ConfigError


@dataclass
class Inner:
    rate: float = 0.02
    """learning rate — 0.02, Evo-NeRF A.1"""
    mode: Literal["a", "b"] = "a"
    """which mode"""


@dataclass
class Outer:
    steps: int = 10
    """training steps"""
    sizes: tuple[int, ...] = (1, 2)
    """layer sizes"""
    inner: Inner = field(default_factory=Inner)


def test_docstrings_under_fields_are_read():
    docs = configs.field_docs(Inner)
    assert docs["rate"] == "learning rate — 0.02, Evo-NeRF A.1"


def test_nested_sections_merge_into_defaults():
    config = configs.from_dict(Outer, {"inner": {"mode": "b"}, "sizes": [3, 4, 5]})
    assert config.inner == Inner(rate=0.02, mode="b")
    assert config.sizes == (3, 4, 5)


def test_unknown_key_names_the_key_and_suggests():
    with pytest.raises(ConfigError, match=r"unknown config key 'inner\.rat'; did you mean 'inner\.rate'"):
        configs.from_dict(Outer, {"inner": {"rat": 1.0}})


@pytest.mark.parametrize(
    "data, message",
    [
        ({"steps": "ten"}, "steps: expected an integer"),
        ({"steps": 1.5}, "steps: expected an integer"),
        ({"inner": {"rate": "fast"}}, "inner.rate: expected a number"),
        ({"inner": {"mode": "c"}}, "inner.mode: 'c' is not one of"),
        ({"sizes": [1, "x"]}, r"sizes\[1\]: expected an integer"),
        ({"inner": 3}, "inner: expected a mapping"),
    ],
)
def test_wrong_types_are_clear_errors(data, message):
    with pytest.raises(ConfigError, match=message):
        configs.from_dict(Outer, data)


def test_int_is_accepted_for_float():
    assert configs.from_dict(Inner, {"rate": 1}).rate == 1.0


def test_overrides_and_yaml_round_trip(tmp_path):
    overrides = configs.parse_overrides(["inner.rate=0.5", "sizes=[7]"])
    config = configs.from_dict(Outer, overrides)
    configs.save_yaml(config, tmp_path / "config.yaml")
    data = yaml.safe_load((tmp_path / "config.yaml").read_text())
    assert configs.from_dict(Outer, data) == config
    with pytest.raises(ConfigError, match="section.key=value"):
        configs.parse_overrides(["novalue"])


def test_presets_load_and_validate_against_the_root_config():
    from evonerf.config import Config

    for preset in configs.PRESETS:
        configs.resolve(Config, preset)
    with pytest.raises(ConfigError, match="unknown preset 'gpu'"):
        configs.load_preset("gpu")
    assert configs.resolve(Config, "cpu").trajectory.width_px == 320
    assert configs.resolve(Config, "paper").trajectory.width_px == 1280


def test_every_config_field_is_documented():
    from evonerf.config import Config

    missing = [name for name, _, _, doc in configs.leaf_fields(Config) if not doc]
    assert not missing, f"config fields without a docstring: {missing}"


def test_lazy_exports_load_on_first_use_and_name_unknown_attributes():
    namespace: dict = {}
    getattr_, dir_ = configs.lazy_exports("pkg", {"sqrt": "math"}, namespace)
    import math

    assert getattr_("sqrt") is math.sqrt and namespace["sqrt"] is math.sqrt  # cached after the first use
    assert dir_() == ["sqrt"]
    with pytest.raises(AttributeError, match="module 'pkg' has no attribute 'cos'"):
        getattr_("cos")
