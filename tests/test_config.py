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
