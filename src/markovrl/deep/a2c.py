"""A2C, advantage actor-critic: the fifth row of the text's section 3.4 table.

Model-free, actor-critic, on-policy (text 3.1-3.3): the synchronous variant of Mnih et
al.'s A3C (2016). ``n_envs`` environments step ``n_steps`` times; the advantages
``A_t`` come from :func:`markovrl.deep.advantages.gae` (``gae_lambda = 1`` gives the
n-step returns of the paper, bootstrapped from the critic at the rollout's end and at
time-limit truncations); then one gradient step on

    L = -mean(A_t log pi(a_t | s_t)) + vf_coef mean((G_t - V(s_t))^2) - ent_coef mean(H(pi(. | s_t)))

with RMSprop (decay 0.99, epsilon outside the square root, as PyTorch and
Stable-Baselines3 have it) or Adam, and gradients clipped to a global norm. The update
is one jitted function. Defaults are Stable-Baselines3's A2C; the ``cartpole`` preset
holds the RL Zoo settings.
Save, load and ``learn`` resume exactly: the resumed run's weights are bit for bit those
of an uninterrupted one on the same machine
(:meth:`markovrl.deep.actor_critic.OnPolicyAgent.save` says what a checkpoint holds).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import jax
import optax

from markovrl.config import described
from markovrl.deep import losses
from markovrl.deep.actor_critic import OnPolicyAgent, OnPolicyConfig, dist_terms
from markovrl.errors import ConfigError

__all__ = ["A2C", "A2CConfig"]


@dataclass(frozen=True)
class A2CConfig(OnPolicyConfig):
    """A2C's settings (Stable-Baselines3's defaults)."""

    optimizer: Literal["rmsprop", "adam"] = field(
        default="rmsprop", metadata=described("rmsprop (decay 0.99) or adam")
    )
    optimizer_eps: float = field(default=1e-5, metadata=described("optimiser epsilon"))

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.optimizer_eps > 0.0:
            raise ConfigError(f"optimizer_eps must be positive; got {self.optimizer_eps}")


class A2C(OnPolicyAgent):
    """Synchronous advantage actor-critic, in JAX."""

    Config: ClassVar[type] = A2CConfig
    algo: ClassVar[str] = "a2c"
    config: A2CConfig

    def _make_optimizer(self, cfg: Any) -> optax.GradientTransformation:
        if cfg.optimizer == "rmsprop":
            inner = optax.scale_by_rms(decay=0.99, eps=cfg.optimizer_eps, eps_in_sqrt=False)
        else:
            inner = optax.scale_by_adam(eps=cfg.optimizer_eps)
        if cfg.max_grad_norm > 0:
            return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), inner)
        return inner

    def _update_uses_key(self) -> bool:
        return False  # one full-batch gradient step: nothing to shuffle

    def _make_update(self) -> Any:
        cfg = self.config
        tx = self.tx
        net, discrete = self.net, self.discrete
        unravel = self._flat.unravel

        def loss_fn(theta: Any, batch: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
            obs, actions = batch["obs"], batch["actions"]
            logp, ent, v = dist_terms(net, discrete, unravel(theta), obs, actions, cfg.fast)
            adv = batch["advantages"]
            if cfg.normalize_advantage:
                adv = losses.normalize_advantages(adv)
            return losses.a2c_loss(
                logp, ent, v, adv, batch["returns"], vf_coef=cfg.vf_coef, ent_coef=cfg.ent_coef
            )

        grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

        def update(
            theta: Any, opt_state: Any, batch: dict[str, Any], key: Any, lr: Any, extra: Any
        ) -> tuple[Any, Any, dict[str, Any]]:
            (loss, aux), grads = grad_fn(theta, batch)
            updates, opt_state = tx.update(grads, opt_state, theta)
            theta = theta - lr * updates
            return theta, opt_state, {**aux, "loss": loss}

        return update
