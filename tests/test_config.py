"""Config dataclasses: unknown keys name close matches, values are typed, flags derive from fields."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from typing import Literal

import pytest

from markovrl.config import (
    add_config_arguments,
    config_from_args,
    config_from_mapping,
    parse_set,
)
from markovrl.errors import ConfigError


@dataclass(frozen=True)
class Toy:
    learning_rate: float = field(default=1e-3, metadata={"help": "step size"})
    batch_size: int = 32
    net: tuple[int, ...] = (64, 64)
    loss: Literal["mse", "huber"] = "mse"
    double: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        if self.learning_rate <= 0:
            raise ConfigError(f"learning_rate must be > 0; got {self.learning_rate}")


def test_unknown_key_names_close_match():
    with pytest.raises(ConfigError, match="learning_rate"):
        config_from_mapping(Toy, {"learning_rat": 0.1})


def test_types_are_converted_or_refused_by_key():
    cfg = config_from_mapping(Toy, {"batch_size": "64", "net": "[256, 256]", "double": "true"})
    assert cfg.batch_size == 64 and cfg.net == (256, 256) and cfg.double is True
    with pytest.raises(ConfigError, match="batch_size must be an integer"):
        config_from_mapping(Toy, {"batch_size": "a lot"})
    with pytest.raises(ConfigError, match="loss must be one of"):
        config_from_mapping(Toy, {"loss": "l1"})
    with pytest.raises(ConfigError, match=r"^checkpoint runs/x: batch_size must be an integer"):
        config_from_mapping(Toy, {"batch_size": 2.5}, where="checkpoint runs/x")  # said where


@pytest.mark.parametrize(
    "field_name,value,message",
    [
        ("gamma", "high", "gamma must be a number; got 'high'"),
        ("alpha", None, "alpha must be a number; got None"),
        ("seed", 2.5, "seed must be an integer; got 2.5"),
        ("tie_break", "last", "tie_break must be one of"),
        ("track_truth", "maybe", "track_truth must be true or false"),
    ],
)
def test_a_config_built_in_python_is_typed_as_a_file_is(field_name, value, message):
    """The agents' own configs check each field's type before comparing it with a bound:
    ``TabularConfig(gamma="high")`` is one ConfigError naming gamma, not a TypeError."""
    from markovrl.tabular import TabularConfig

    with pytest.raises(ConfigError, match=message.replace("(", r"\(")):
        TabularConfig(**{field_name: value})


def test_numpy_numbers_and_python_spellings_become_the_field_types():
    np = pytest.importorskip("numpy")
    from markovrl.tabular import MonteCarloConfig, TabularConfig

    cfg = TabularConfig(seed=np.int64(3), gamma=np.float32(0.5), alpha=1, track_truth=np.True_)
    assert (cfg.seed, cfg.gamma, cfg.alpha, cfg.track_truth) == (3, 0.5, 1.0, True)
    assert type(cfg.seed) is int and type(cfg.gamma) is float and type(cfg.alpha) is float
    assert MonteCarloConfig(gamma="0.9").gamma == 0.9  # as a TOML file or --set gives it
    with pytest.raises(ConfigError, match="visit must be one of"):
        MonteCarloConfig(visit="last")


def test_deep_configs_are_typed_too():
    pytest.importorskip("jax")
    from markovrl.deep.dqn import DQNConfig
    from markovrl.deep.ppo import PPOConfig

    with pytest.raises(ConfigError, match="learning_rate must be a number; got 'fast'"):
        DQNConfig(learning_rate="fast")
    with pytest.raises(ConfigError, match=r"n_envs must be an integer; got 2\.5"):
        PPOConfig(n_envs=2.5)
    with pytest.raises(ConfigError, match="clip_range must be a number"):
        PPOConfig(clip_range=[0.2])
    cfg = DQNConfig(net_arch=[32, 32], buffer_size=1e4)  # a list and a float, as people write them
    assert cfg.net_arch == (32, 32) and cfg.buffer_size == 10_000
    assert hash(cfg) == hash(DQNConfig(net_arch=(32, 32), buffer_size=10_000))


def test_validation_runs():
    with pytest.raises(ConfigError, match="learning_rate must be > 0"):
        config_from_mapping(Toy, {"learning_rate": -1})


def test_malformed_set():
    with pytest.raises(ConfigError, match="key=value"):
        parse_set(["learning_rate"])


def test_flags_override_set_override_base():
    p = argparse.ArgumentParser()
    p.add_argument("--set", action="append", default=[])
    add_config_arguments(p, Toy)
    ns = p.parse_args(["--set", "batch_size=8", "--learning-rate", "0.5"])
    cfg = config_from_args(Toy, ns, base={"batch_size": 4, "learning_rate": 0.1, "seed": 3})
    assert (cfg.batch_size, cfg.learning_rate, cfg.seed) == (8, 0.5, 3)


@dataclass(frozen=True)
class Percent:
    fraction: float = field(default=0.1, metadata={"help": "share of the run (10% by default)"})


def test_help_with_percent_sign_renders():
    p = argparse.ArgumentParser()
    add_config_arguments(p, Percent)
    assert "10% by default" in p.format_help()
