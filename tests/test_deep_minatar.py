"""MinAtar's DQN (Young & Tian 2019): its network, the ``minatar`` preset, and a short learning check."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import jax
import numpy as np
import pytest

from markovrl.agent import evaluate_policy_in_env
from markovrl.config import config_from_mapping, load_preset
from markovrl.deep.dqn import DQN, DQNConfig
from markovrl.deep.networks import MinAtarCNN, QNetwork, make_torso
from markovrl.envs.make import make_env
from markovrl.errors import ConfigError

ID = "markovrl/MinAtar-Breakout-v0"


def preset_config(**over: Any) -> DQNConfig:
    preset = {k: v for k, v in load_preset("dqn", "minatar").items() if not k.startswith("__")}
    return config_from_mapping(DQNConfig, {**preset, **over})


def reference_q(p: Any, x: np.ndarray) -> np.ndarray:
    """MinAtar's network written out in numpy: a 3x3 'valid' convolution, stride 1, then
    two affine layers, ReLU between, flattening (row, column, channel)."""
    p = jax.tree.map(np.asarray, p)["params"]
    k, b = p["MinAtarCNN_0"]["conv"]["kernel"], p["MinAtarCNN_0"]["conv"]["bias"]
    n = x.shape[0]
    conv = np.zeros((n, 8, 8, k.shape[-1]))
    for i in range(8):
        for j in range(8):
            conv[:, i, j] = np.einsum("bhwc,hwco->bo", x[:, i : i + 3, j : j + 3, :], k) + b
    h = np.maximum(conv, 0).reshape(n, -1)
    d = p["MinAtarCNN_0"]["dense"]
    h = np.maximum(h @ d["kernel"] + d["bias"], 0)
    return np.asarray(h @ p["q"]["kernel"] + p["q"]["bias"])


def test_network_is_the_papers_conv_and_dense_layer() -> None:
    net = QNetwork(n_actions=6, torso="minatar_cnn")
    x = (np.random.default_rng(0).random((5, 10, 10, 4)) < 0.3).astype(np.uint8)
    params = net.init(jax.random.PRNGKey(0), x)
    shapes = jax.tree.map(lambda a: a.shape, params)["params"]
    assert shapes["MinAtarCNN_0"]["conv"] == {"kernel": (3, 3, 4, 16), "bias": (16,)}
    assert shapes["MinAtarCNN_0"]["dense"] == {"kernel": (8 * 8 * 16, 128), "bias": (128,)}
    assert shapes["q"] == {"kernel": (128, 6), "bias": (6,)}
    # examples/dqn.py's PyTorch QNetwork: 4*16*9+16 + 1024*128+128 + 128*6+6 parameters
    assert sum(a.size for a in jax.tree.leaves(params)) == 592 + 131_200 + 774 == 132_566
    q = np.asarray(net.apply(params, x))
    np.testing.assert_allclose(q, reference_q(params, x.astype(np.float64)), rtol=1e-4, atol=1e-5)
    # the 0/1 channels are used as they are: bytes, booleans and floats give the same Q
    np.testing.assert_array_equal(q, np.asarray(net.apply(params, x.astype(bool))))
    np.testing.assert_array_equal(q, np.asarray(net.apply(params, x.astype(np.float32))))
    assert isinstance(make_torso("minatar_cnn"), MinAtarCNN)
    with pytest.raises(ConfigError, match="minatar_cnn"):
        make_torso("minatar")


def test_preset_holds_the_authors_constants() -> None:
    """The constants of MinAtar's examples/dqn.py, each in the preset."""
    cfg = preset_config()
    got = {
        "torso": cfg.torso,
        "optimizer": cfg.optimizer,
        "learning_rate": cfg.learning_rate,  # STEP_SIZE
        "buffer_size": cfg.buffer_size,  # REPLAY_BUFFER_SIZE
        "learning_starts": cfg.learning_starts,  # REPLAY_START_SIZE
        "batch_size": cfg.batch_size,  # BATCH_SIZE
        "gamma": cfg.gamma,  # GAMMA
        "train_freq": cfg.train_freq,  # TRAINING_FREQ
        "target_update_interval": cfg.target_update_interval,  # TARGET_NETWORK_UPDATE_FREQ
        "target_update_unit": cfg.target_update_unit,  # it counts policy-net updates
        "loss": cfg.loss,  # smooth_l1_loss
        "exploration_initial_eps": cfg.exploration_initial_eps,  # EPSILON
        "exploration_final_eps": cfg.exploration_final_eps,  # END_EPSILON
        "exploration_steps": cfg.exploration_steps,  # FIRST_N_FRAMES
        "max_grad_norm": cfg.max_grad_norm,  # no clipping
    }
    assert got == {
        "torso": "minatar_cnn",
        "optimizer": "rmsprop_torch",
        "learning_rate": 0.00025,
        "buffer_size": 100_000,
        "learning_starts": 5_000,
        "batch_size": 32,
        "gamma": 0.99,
        "train_freq": 1,
        "target_update_interval": 1_000,
        "target_update_unit": "updates",
        "loss": "huber",
        "exploration_initial_eps": 1.0,
        "exploration_final_eps": 0.1,
        "exploration_steps": 100_000,
        "max_grad_norm": 0.0,
    }
    data = tomllib.loads((resources.files("markovrl") / "presets" / "minatar.toml").read_text())
    assert data["env"]["id"] == ID
    assert data["dqn"]["run"]["steps"] == 5_000_000  # NUM_FRAMES


def test_dqn_on_minatar_stores_bytes_and_acts_with_the_cnn() -> None:
    agent = DQN(make_env(ID), preset_config())
    assert isinstance(agent.net, QNetwork) and agent.net.torso == "minatar_cnn"
    assert agent.obs_shape == (10, 10, 4) and agent.n_actions == 6
    # uint8 frames: 400 bytes each, observation and next observation for 100k transitions
    assert agent.buffer.obs.dtype == np.uint8
    assert agent.buffer.obs.nbytes + agent.buffer.next_obs.nbytes == 2 * 100_000 * 400
    obs, _ = agent.env.reset(seed=0)
    q = agent.q_values(obs)
    assert q.shape == (6,) and agent.act(obs) == int(np.argmax(q))


@pytest.mark.parametrize("kind", ["rmsprop", "rmsprop_torch"])
def test_rmsprop_adds_eps_inside_or_outside_the_square_root(kind: str) -> None:
    """Two steps of centred RMSProp (decay 0.95, eps 0.01) from zero state, by hand:
    v <- 0.95 v + 0.05 g^2, m <- 0.95 m + 0.05 g, step -lr g / sqrt(v - m^2 + eps) for
    DeepMind's form, -lr g / (sqrt(v - m^2) + eps) for PyTorch's (torch.optim.RMSprop)."""
    import jax.numpy as jnp

    lr = 2.5e-4
    agent = DQN(make_env(ID), preset_config(optimizer=kind))
    opt = agent._fns["opt"]
    params = {"w": jnp.zeros(3)}
    state = opt.init(params)
    v = m = np.zeros(3)
    for g in (np.array([0.1, -0.002, 3.0]), np.array([0.05, 0.004, -1.0])):
        updates, state = opt.update({"w": jnp.asarray(g, dtype=jnp.float32)}, state, params)
        v, m = 0.95 * v + 0.05 * g**2, 0.95 * m + 0.05 * g
        if kind == "rmsprop":
            expected = -lr * g / np.sqrt(v - m**2 + 0.01)
        else:
            expected = -lr * g / (np.sqrt(v - m**2) + 0.01)
        np.testing.assert_allclose(np.asarray(updates["w"]), expected, rtol=1e-4)


def test_bad_network_names_the_choices() -> None:
    with pytest.raises(ConfigError, match="minatar_cnn"):
        DQNConfig(torso="minatar")  # type: ignore[arg-type]


@pytest.mark.slow
def test_short_run_beats_the_random_policy() -> None:
    """6,000 frames with the paper's network and replay (the schedule compressed: Adam at
    1e-3, learning from frame 500, epsilon to 0.1 over 3,000 frames, the target copied every
    250 updates): the loss stays finite and the greedy policy scores more than the uniform
    random policy on the same 50 seeds (measured on seeds 0-2: greedy 3.2-3.4, random 0.42)."""
    cfg = preset_config(
        optimizer="adam",
        learning_rate=1e-3,
        learning_starts=500,
        exploration_steps=3_000,
        target_update_interval=250,
        seed=0,
    )
    agent = DQN(make_env(ID), cfg)
    out = agent.learn(6_000)
    assert out["steps"] == 6_000 and out["n_updates"] == 5_500
    assert out["last_loss"] is not None and np.isfinite(out["last_loss"])
    greedy = agent.evaluate(episodes=50, seed=0)
    rng = np.random.default_rng(0)
    rand = evaluate_policy_in_env(make_env(ID), lambda o: int(rng.integers(6)), episodes=50, seed=0)
    assert greedy.mean_return > rand.mean_return, (greedy.mean_return, rand.mean_return)


@pytest.mark.slow
def test_train_command_runs_the_preset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from markovrl.cli import main

    out = tmp_path / "run"
    argv = ["train", "dqn", "--env", ID, "--preset", "minatar", "--steps", "600"]
    rc = main([*argv, "--quiet", "--out", str(out)])
    assert rc == 0
    assert "warning: learning_starts 5000 is beyond the run of 600 steps" in capsys.readouterr().err
    saved = tomllib.loads((out / "config.toml").read_text())
    assert saved["agent"]["torso"] == "minatar_cnn"
    assert (out / "checkpoint").is_dir()
