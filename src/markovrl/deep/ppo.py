"""PPO, proximal policy optimisation: the last row of the text's section 3.4 table.

Model-free, actor-critic, on-policy (text 3.1-3.3). After each rollout of
``n_envs * n_steps`` steps, advantages ``A_t`` come from GAE(lambda)
(:func:`markovrl.deep.advantages.gae`, bootstrapping truncated episodes) and the policy
takes ``n_epochs`` passes of minibatch gradient steps on the clipped surrogate of
Schulman et al. (2017),

    L(theta) = -E[min(rho_t A_t, clip(rho_t, 1 - eps, 1 + eps) A_t)],
    rho_t = pi(a_t | s_t; theta) / pi_old(a_t | s_t),

plus ``vf_coef`` times the critic's squared error to the GAE returns (optionally clipped
around the old values) minus ``ent_coef`` times the policy's entropy. Advantages are
standardised per minibatch; the step size and clip range can decay linearly to 0 over
``schedule_steps`` (the budget, unless set); gradients are clipped to a global norm; a target KL stops the epochs early
(when the approximate KL of a minibatch exceeds 1.5 times it, as Stable-Baselines3
does). Every epoch and minibatch of one update runs inside one jitted ``lax.scan``;
with the Nature CNN they loop in Python around one jitted minibatch step instead, since
XLA:CPU runs a convolution's gradient inside a loop many times slower (same update).
Defaults are Stable-Baselines3's; the ``cartpole`` and ``pendulum`` presets hold the
RL Zoo settings, and ``gridmaze`` settings that reach the DP-optimal policy of the text's
maze (``reward_scale`` 0.01 brings its -100 and +1000 within the critic's reach).
Save, load and ``learn`` resume exactly: the resumed run's weights are bit for bit those
of an uninterrupted one on the same machine
(:meth:`markovrl.deep.actor_critic.OnPolicyAgent.save` says what a checkpoint holds).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import jax
import jax.numpy as jnp
import optax

from markovrl.config import described
from markovrl.deep import losses
from markovrl.deep.actor_critic import OnPolicyAgent, OnPolicyConfig, dist_terms
from markovrl.errors import ConfigError

__all__ = ["PPO", "PPOConfig"]


@dataclass(frozen=True)
class PPOConfig(OnPolicyConfig):
    """PPO's settings (Stable-Baselines3's defaults)."""

    n_steps: int = field(default=2048, metadata=described("steps per environment per rollout"))
    gae_lambda: float = field(default=0.95, metadata=described("GAE trace parameter, in [0, 1]"))
    learning_rate: float = field(default=3e-4, metadata=described("Adam step size"))
    normalize_advantage: bool = field(
        default=True, metadata=described("standardise advantages per minibatch")
    )
    batch_size: int = field(
        default=64, metadata=described("minibatch size; must divide n_envs * n_steps")
    )
    n_epochs: int = field(default=10, metadata=described("passes over each rollout"))
    clip_range: float = field(default=0.2, metadata=described("surrogate clip epsilon, > 0"))
    clip_schedule: Literal["constant", "linear"] = field(
        default="constant", metadata=described("constant, or linear decay to 0 over schedule_steps")
    )
    clip_range_vf: float | None = field(
        default=None, metadata=described("clip the value update around the old values (None: off)")
    )
    target_kl: float | None = field(
        default=None, metadata=described("stop an update's epochs when KL > 1.5 * target_kl")
    )
    adam_eps: float = field(default=1e-5, metadata=described("Adam epsilon"))

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.batch_size < 1 or self.n_epochs < 1:
            raise ConfigError(
                f"batch_size and n_epochs must be >= 1; got {self.batch_size}, {self.n_epochs}"
            )
        rollout = self.n_envs * self.n_steps
        if rollout % self.batch_size != 0:
            raise ConfigError(
                f"batch_size {self.batch_size} does not divide the rollout "
                f"n_envs * n_steps = {self.n_envs} * {self.n_steps} = {rollout}"
            )
        if not (self.clip_range > 0.0 and math.isfinite(self.clip_range)):
            raise ConfigError(f"clip_range must be positive; got {self.clip_range}")
        if self.clip_range_vf is not None and not self.clip_range_vf > 0.0:
            raise ConfigError(f"clip_range_vf must be positive or None; got {self.clip_range_vf}")
        if self.target_kl is not None and not self.target_kl > 0.0:
            raise ConfigError(f"target_kl must be positive or None; got {self.target_kl}")
        if not self.adam_eps > 0.0:
            raise ConfigError(f"adam_eps must be positive; got {self.adam_eps}")


def _where_tree(cond: Any, new: Any, old: Any) -> Any:
    return jax.tree_util.tree_map(lambda a, b: jnp.where(cond, a, b), new, old)


class PPO(OnPolicyAgent):
    """Proximal policy optimisation with the clipped surrogate, in JAX."""

    Config: ClassVar[type] = PPOConfig
    algo: ClassVar[str] = "ppo"
    update_metrics: ClassVar[tuple[str, ...]] = (
        "policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "loss",
        "gradient_steps", "clip_range",
    )  # fmt: skip
    config: PPOConfig

    def _make_optimizer(self, cfg: Any) -> optax.GradientTransformation:
        clip = optax.clip_by_global_norm(cfg.max_grad_norm) if cfg.max_grad_norm > 0 else None
        adam = optax.scale_by_adam(eps=cfg.adam_eps)
        return optax.chain(clip, adam) if clip is not None else adam

    def _update_extras(self, progress_remaining: float) -> dict[str, float]:
        cfg = self.config
        c = cfg.clip_range * (progress_remaining if cfg.clip_schedule == "linear" else 1.0)
        return {"clip_range": c}

    def _update_uses_key(self) -> bool:
        cfg = self.config
        return cfg.n_envs * cfg.n_steps > cfg.batch_size  # minibatches are shuffled

    def _make_update(self) -> Any:
        cfg = self.config
        tx = self.tx
        net, discrete = self.net, self.discrete
        target_kl = cfg.target_kl
        clip_vf = cfg.clip_range_vf
        unravel = self._flat.unravel

        def loss_fn(theta: Any, mb: dict[str, Any], clip: Any) -> tuple[Any, dict[str, Any]]:
            params = unravel(theta)
            logp, ent, v = dist_terms(net, discrete, params, mb["obs"], mb["actions"], cfg.fast)
            adv = mb["advantages"]
            if cfg.normalize_advantage and cfg.batch_size > 1:
                adv = losses.normalize_advantages(adv)
            return losses.ppo_loss(
                logp, mb["log_probs"], ent, v, mb["values"], adv, mb["returns"],
                clip_range=clip, vf_coef=cfg.vf_coef, ent_coef=cfg.ent_coef, clip_range_vf=clip_vf,
            )  # fmt: skip

        grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

        def minibatch_step(
            carry: Any, batch: dict[str, Any], idx: Any, clip: Any, lr: Any
        ) -> tuple[Any, dict[str, Any]]:
            """One gradient step on the minibatch ``idx`` of ``batch`` (None: all of it)."""
            theta, opt_state, go = carry
            mb = batch if idx is None else jax.tree_util.tree_map(lambda x: x[idx], batch)
            (loss, aux), grads = grad_fn(theta, mb, clip)
            if target_kl is None:
                updates, opt_state = tx.update(grads, opt_state, theta)
                theta = theta - lr * updates
            else:
                go = go & (aux["approx_kl"] <= 1.5 * target_kl)
                updates, new_opt = tx.update(grads, opt_state, theta)
                theta = jnp.where(go, theta - lr * updates, theta)
                opt_state = _where_tree(go, new_opt, opt_state)
            return (theta, opt_state, go), {**aux, "loss": loss, "stepped": go}

        self._minibatch_step = minibatch_step  # (the host loop below jits it on its own)

        def update(
            theta: Any, opt_state: Any, batch: dict[str, Any], key: Any, lr: Any, extra: Any
        ) -> tuple[Any, Any, dict[str, Any]]:
            clip = extra["clip_range"]
            n, n_mb, size = _minibatches(batch["advantages"].shape[0], cfg.batch_size)

            def epoch(carry: Any, k: Any) -> tuple[Any, dict[str, Any]]:
                if n_mb == 1:  # one minibatch is the whole rollout: its order cannot matter
                    carry, aux = minibatch_step(carry, batch, None, clip, lr)
                    return carry, jax.tree_util.tree_map(lambda x: x[None], aux)
                perm = jax.random.permutation(k, n)[: n_mb * size].reshape(n_mb, size)
                return jax.lax.scan(
                    lambda c, idx: minibatch_step(c, batch, idx, clip, lr), carry, perm
                )

            keys = jax.random.split(key, cfg.n_epochs)
            (theta, opt_state, _), aux = jax.lax.scan(
                epoch, (theta, opt_state, jnp.bool_(True)), keys
            )
            return theta, opt_state, _epoch_metrics(aux, clip)

        return update

    def _host_loop(self) -> bool:
        # XLA:CPU runs a convolution's gradient inside a loop many times slower than
        # outside one (the DQN module has the same note): with the Nature CNN the epochs
        # and minibatches loop in Python over one jitted minibatch step
        return self.config.torso == "nature_cnn"

    def _compile(self) -> tuple[Any, ...]:
        fns = super()._compile()
        if not self._host_loop():
            return fns
        return (*fns[:-1], self._looped_train_step())  # the train step is last

    def _looped_train_step(self) -> Any:
        """``train_step`` with the same key use and metrics as the scanned one, looped here."""
        cfg = self.config
        uses_key = self._update_uses_key()
        step = jax.jit(self._minibatch_step)

        @functools.partial(jax.jit, static_argnums=1)
        def permutations(key: Any, rows: int) -> tuple[Any, Any]:
            n, n_mb, size = _minibatches(rows, cfg.batch_size)
            if uses_key:
                key, sub = jax.random.split(key)
            else:
                sub = key
            keys = jax.random.split(sub, cfg.n_epochs)
            perm = jax.vmap(lambda k: jax.random.permutation(k, n))(keys)
            return key, perm[:, : n_mb * size].reshape(cfg.n_epochs, n_mb, size)

        @jax.jit
        def metrics(aux: dict[str, Any], clip: Any) -> dict[str, Any]:
            return _epoch_metrics(aux, clip)

        def train_step(
            theta: Any, opt_state: Any, key: Any, batch: dict[str, Any], lr: Any, extra: Any
        ) -> tuple[Any, Any, Any, Any]:
            clip = extra["clip_range"]
            batch = jax.device_put(batch)
            rows = int(batch["advantages"].shape[0])
            n_mb = _minibatches(rows, cfg.batch_size)[1]
            key, perms = permutations(key, rows)
            carry = (theta, opt_state, jnp.bool_(True))
            auxs = []
            for e in range(cfg.n_epochs):
                for j in range(n_mb):
                    idx = None if n_mb == 1 else perms[e, j]
                    carry, aux = step(carry, batch, idx, clip, lr)
                    auxs.append(aux)
            stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *auxs)
            return carry[0], carry[1], key, metrics(stacked, clip)

        return train_step


def _minibatches(n: int, batch_size: int) -> tuple[int, int, int]:
    """``(rows, minibatches, their size)`` of an epoch over a rollout of ``n`` rows.

    A whole rollout has ``n / batch_size`` minibatches of ``batch_size`` (the config
    checks it divides); a run's last, shorter rollout has as many whole minibatches of
    at least ``batch_size`` rows as fit (at least one), its few leftover rows unused.
    """
    n_mb = max(1, n // batch_size)
    return n, n_mb, n // n_mb


def _epoch_metrics(aux: dict[str, Any], clip: Any) -> dict[str, Any]:
    """The update's metrics: each minibatch step's, averaged over the steps taken."""
    aux = dict(aux)
    stepped = aux.pop("stepped").astype(jnp.float32)
    w = stepped / jnp.maximum(stepped.sum(), 1.0)
    metrics = {k: (v * w).sum() for k, v in aux.items()}
    metrics["gradient_steps"] = stepped.sum()
    metrics["clip_range"] = clip
    return metrics
