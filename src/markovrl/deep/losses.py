"""The losses of deep RL as pure functions: DQN (text section 5), Double DQN, A2C and PPO.

Text section 5 trains ``Q(s, a; theta)`` on ``L(theta) = E[(y - Q(s_t, a_t; theta))^2]``
with ``y = r + gamma max_a' Q(s_{t+1}, a'; theta^-)`` from a lagged copy ``theta^-``
(Mnih et al. 2015, who also clip the error's gradient with the Huber loss):
:func:`td_loss` is that loss on a target from :mod:`markovrl.bellman`
(:func:`~markovrl.bellman.q_learning_target`, or :func:`double_dqn_target` for van Hasselt
et al. 2016's Double DQN), and :func:`hard_update` / :func:`polyak_update` move
``theta^-``. The actor-critic losses are :func:`a2c_loss` (Mnih et al. 2016) and
:func:`ppo_loss` (Schulman et al. 2017's clipped surrogate), over the categorical and
diagonal Gaussian policies' log-probabilities and entropies. Each function is one
equation over a leading batch axis, holds no environment, buffer, network or optimiser,
and names time as rlax does (``_tm1`` for the transition's first step, ``_t`` for the
step after); termination lives in ``discount_t = gamma * (1 - terminated)``, so a
time-limit truncation still bootstraps. They take numpy arrays (and return numpy) or
JAX arrays (inside ``jax.jit`` and ``jax.grad`` too); targets and advantages are
constants of the gradient.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np

from markovrl.bellman import bellman_error, double_q_learning_target
from markovrl.errors import ConfigError

Array = Any  # a numpy or jax.numpy array

__all__ = [
    "a2c_loss",
    "approx_kl",
    "categorical_entropy",
    "categorical_log_prob",
    "categorical_log_prob_and_entropy",
    "clip_fraction",
    "clipped_surrogate_loss",
    "clipped_value_loss",
    "double_dqn_target",
    "gaussian_entropy",
    "gaussian_log_prob",
    "hard_update",
    "huber_loss",
    "normalize_advantages",
    "policy_gradient_loss",
    "polyak_update",
    "ppo_loss",
    "td_loss",
    "value_loss",
]

_LOG_2PI = math.log(2.0 * math.pi)


def _xp(*xs: Any) -> Any:
    """jax.numpy when any argument is a JAX array (a tracer included), else numpy."""
    return jnp if any(isinstance(x, jax.Array) for x in xs) else np


def _constant(x: Array) -> Array:
    """``x`` as a constant of the gradient (``stop_gradient``; numpy has no gradient)."""
    return jax.lax.stop_gradient(x) if isinstance(x, jax.Array) else x


def _q_of_action(q: Array, a: Array) -> Array:
    """``Q(s, a)`` of the action taken in each row: a gather along the last axis."""
    xp = _xp(q, a)
    idx = xp.asarray(a)[..., None].astype(xp.int32)
    return xp.take_along_axis(q, idx, axis=-1)[..., 0]


def _log_pi_of_action(log_pi: Array, a: Array) -> Array:
    """``log pi(a | s)`` of the action taken in each row, as a masked sum.

    It equals the gather exactly (every other term is an exact 0), and XLA:CPU compiles
    it, with its gradient, faster than a gather and its scatter.
    """
    xp = _xp(log_pi, a)
    a = xp.asarray(a)
    mask = a[..., None].astype(xp.int32) == xp.arange(log_pi.shape[-1], dtype=xp.int32)
    return xp.where(mask, log_pi, 0.0).sum(-1)


# --------------------------------------------------------------------------- DQN (section 5)
def huber_loss(x: Array, delta: float = 1.0) -> Array:
    """Huber's loss: ``x^2 / 2`` for ``|x| <= delta``, ``delta (|x| - delta / 2)`` beyond.

    Its gradient is the error clipped to ``[-delta, delta]``, the clipping of Mnih et al.
    (2015). Written as ``optax.huber_loss`` writes it (the quadratic part capped at
    ``delta``, then the linear rest), whose numbers it gives.
    """
    xp = _xp(x)
    abs_x = xp.abs(x)
    quadratic = xp.minimum(abs_x, delta)
    return 0.5 * quadratic**2 + delta * (abs_x - quadratic)


def td_loss(
    q_tm1: Array,
    a_tm1: Array,
    target_tm1: Array,
    *,
    loss: Literal["huber", "squared"] = "huber",
    huber_delta: float = 1.0,
    weights: Array | None = None,
) -> tuple[Array, Array]:
    """``L(theta) = mean_i w_i l(delta_i)``, ``delta_i = y_i - Q(s_i, a_i; theta)`` (text 5).

    ``q_tm1`` holds ``Q(s_t, . ; theta)`` (batch, actions), ``a_tm1`` the actions taken and
    ``target_tm1`` the targets ``y`` (from :func:`markovrl.bellman.q_learning_target` on
    the target network's values, or :func:`double_dqn_target`), a constant of the
    gradient. ``l`` is the square (the text's ``L``) or :func:`huber_loss`; ``weights`` are
    prioritized replay's importance weights (None: all 1). Returns the loss, a mean over
    the batch, and the TD errors ``delta`` (for new priorities).

    >>> import numpy as np
    >>> loss, delta = td_loss(np.array([[1.0, 2.0]]), np.array([1]), np.array([5.0]))
    >>> float(loss), float(delta[0])
    (2.5, 3.0)
    """
    if loss not in ("huber", "squared"):
        raise ConfigError(f"loss must be huber or squared; got {loss!r}")
    xp = _xp(q_tm1, target_tm1, weights)
    delta = bellman_error(_constant(target_tm1), _q_of_action(q_tm1, a_tm1))
    per = huber_loss(delta, huber_delta) if loss == "huber" else xp.square(delta)
    if weights is not None:
        per = weights * per
    return xp.mean(per), delta


def double_dqn_target(r_t: Array, discount_t: Array, q_t_target: Array, q_t_online: Array) -> Array:
    """Double DQN's ``y = r + discount Q(s', argmax_a' Q(s', a'; theta); theta^-)``.

    The online network ``theta`` selects the next action and the target network
    ``theta^-`` values it (van Hasselt et al. 2016), through
    :func:`markovrl.bellman.double_q_learning_target`.
    """
    return double_q_learning_target(r_t, discount_t, q_t_target, _constant(q_t_online))


def hard_update(online_params: Any) -> Any:
    """``theta^- <- theta``: a copy of the online parameter tree (Mnih et al.'s every C steps)."""
    return jax.tree_util.tree_map(lambda p: _xp(p).asarray(p, copy=True), online_params)


def polyak_update(target_params: Any, online_params: Any, tau: float) -> Any:
    """``theta^- <- tau theta + (1 - tau) theta^-`` over parameter trees (Polyak averaging).

    ``tau = 1`` is :func:`hard_update` and returns its copy, so that no ``0 * theta^-``
    term is computed (it would turn an infinite ``theta^-`` into nan).
    """
    if isinstance(tau, (int, float)):
        if not 0.0 <= tau <= 1.0:
            raise ConfigError(f"tau must be in [0, 1]; got {tau}")
        if tau == 1.0:
            return hard_update(online_params)
    return jax.tree_util.tree_map(
        lambda t, p: tau * p + (1.0 - tau) * t, target_params, online_params
    )


# --------------------------------------------------------------------------- distributions
def _log_softmax(logits: Array) -> Array:
    xp = _xp(logits)
    shifted = logits - _constant(xp.max(logits, axis=-1, keepdims=True))
    return shifted - xp.log(xp.sum(xp.exp(shifted), axis=-1, keepdims=True))


def _entropy(log_pi: Array) -> Array:
    return -(_xp(log_pi).exp(log_pi) * log_pi).sum(-1)


def categorical_log_prob(logits_t: Array, a_t: Array) -> Array:
    """``log pi(a | s)`` of the categorical policy ``pi(. | s) = softmax(logits)``."""
    return _log_pi_of_action(_log_softmax(logits_t), a_t)


def categorical_entropy(logits_t: Array) -> Array:
    """``H(pi(. | s)) = -sum_a pi(a|s) log pi(a|s)`` of ``softmax(logits)``, in nats."""
    return _entropy(_log_softmax(logits_t))


def categorical_log_prob_and_entropy(logits_t: Array, a_t: Array) -> tuple[Array, Array]:
    """:func:`categorical_log_prob` and :func:`categorical_entropy` from one log-softmax.

    An actor-critic loss wants both: their gradients then meet before the log-softmax
    and go through it once.
    """
    log_pi = _log_softmax(logits_t)
    return _log_pi_of_action(log_pi, a_t), _entropy(log_pi)


def gaussian_log_prob(mean_t: Array, log_std: Array, a_t: Array) -> Array:
    """``log N(a; mean, diag(exp(log_std))^2)``, summed over the action's dimensions."""
    xp = _xp(mean_t, log_std, a_t)
    z = (a_t - mean_t) * xp.exp(-log_std)
    return (-0.5 * z**2 - log_std - 0.5 * _LOG_2PI).sum(-1)


def gaussian_entropy(log_std: Array) -> Array:
    """Entropy of the diagonal Gaussian, ``sum_i (log_std_i + (1 + log 2 pi) / 2)`` nats."""
    return (log_std + 0.5 * (1.0 + _LOG_2PI)).sum(-1)


# --------------------------------------------------------------------------- actor-critic
def normalize_advantages(advantage_t: Array, eps: float = 1e-8) -> Array:
    """``(A - mean A) / (std A + eps)``: advantages standardised over the batch."""
    xp = _xp(advantage_t)
    return (advantage_t - xp.mean(advantage_t)) / (xp.std(advantage_t) + eps)


def policy_gradient_loss(log_prob_t: Array, advantage_t: Array) -> Array:
    """``-mean(A_t log pi(a_t | s_t))``: its gradient is the policy gradient, negated."""
    return -(_constant(advantage_t) * log_prob_t).mean()


def value_loss(value_t: Array, return_t: Array) -> Array:
    """``mean((G_t - V(s_t))^2)``: the critic's squared error to the returns."""
    return ((return_t - value_t) ** 2).mean()


def clipped_value_loss(
    value_t: Array, old_value_t: Array, return_t: Array, clip_range_vf: float
) -> Array:
    """``mean(max((G - V)^2, (G - V_clip)^2))``, ``V_clip = V_old + clip(V - V_old, +-eps_v)``."""
    xp = _xp(value_t, old_value_t)
    v_clip = old_value_t + xp.clip(value_t - old_value_t, -clip_range_vf, clip_range_vf)
    return xp.maximum((return_t - value_t) ** 2, (return_t - v_clip) ** 2).mean()


def clipped_surrogate_loss(
    log_prob_t: Array, old_log_prob_t: Array, advantage_t: Array, clip_range: float
) -> Array:
    """PPO's ``-mean(min(rho A, clip(rho, 1 - eps, 1 + eps) A))``, ``rho = pi / pi_old``."""
    xp = _xp(log_prob_t, old_log_prob_t)
    ratio = xp.exp(log_prob_t - old_log_prob_t)
    adv = _constant(advantage_t)
    return -xp.minimum(adv * ratio, adv * xp.clip(ratio, 1.0 - clip_range, 1.0 + clip_range)).mean()


def approx_kl(log_prob_t: Array, old_log_prob_t: Array) -> Array:
    """``mean((rho - 1) - log rho)``: an unbiased, non-negative estimate of ``KL(pi_old || pi)``."""
    log_ratio = log_prob_t - old_log_prob_t
    return ((_xp(log_ratio).exp(log_ratio) - 1.0) - log_ratio).mean()


def clip_fraction(log_prob_t: Array, old_log_prob_t: Array, clip_range: float) -> Array:
    """The fraction of the batch whose ratio ``rho`` lies outside ``[1 - eps, 1 + eps]``."""
    xp = _xp(log_prob_t, old_log_prob_t)
    ratio = xp.exp(log_prob_t - old_log_prob_t)
    return (xp.abs(ratio - 1.0) > clip_range).mean()


def a2c_loss(
    log_prob_t: Array,
    entropy_t: Array,
    value_t: Array,
    advantage_t: Array,
    return_t: Array,
    *,
    vf_coef: float = 0.5,
    ent_coef: float = 0.0,
) -> tuple[Array, dict[str, Array]]:
    """A2C's ``L = -mean(A log pi(a|s)) + vf_coef mean((G - V)^2) - ent_coef mean(H)``.

    Returns the loss and its terms ``policy_loss``, ``value_loss`` and ``entropy`` (the
    mean entropy, the bonus before its sign and weight).
    """
    pg = policy_gradient_loss(log_prob_t, advantage_t)
    v_loss = value_loss(value_t, return_t)
    entropy = entropy_t.mean()
    loss = pg + ent_coef * -entropy + vf_coef * v_loss
    return loss, {"policy_loss": pg, "value_loss": v_loss, "entropy": entropy}


def ppo_loss(
    log_prob_t: Array,
    old_log_prob_t: Array,
    entropy_t: Array,
    value_t: Array,
    old_value_t: Array,
    advantage_t: Array,
    return_t: Array,
    *,
    clip_range: float = 0.2,
    vf_coef: float = 0.5,
    ent_coef: float = 0.0,
    clip_range_vf: float | None = None,
) -> tuple[Array, dict[str, Array]]:
    """PPO's ``L = L^CLIP + vf_coef L^V - ent_coef mean(H)`` (Schulman et al. 2017).

    ``L^CLIP`` is :func:`clipped_surrogate_loss`; ``L^V`` is :func:`value_loss`, or
    :func:`clipped_value_loss` around ``old_value_t`` when ``clip_range_vf`` is given.
    Returns the loss and ``policy_loss``, ``value_loss``, ``entropy`` and the diagnostics
    ``approx_kl`` (:func:`approx_kl`) and ``clip_fraction`` (:func:`clip_fraction`).
    """
    pg = clipped_surrogate_loss(log_prob_t, old_log_prob_t, advantage_t, clip_range)
    if clip_range_vf is None:
        v_loss = value_loss(value_t, return_t)
    else:
        v_loss = clipped_value_loss(value_t, old_value_t, return_t, clip_range_vf)
    entropy = entropy_t.mean()
    loss = pg + ent_coef * -entropy + vf_coef * v_loss
    return loss, {
        "policy_loss": pg,
        "value_loss": v_loss,
        "entropy": entropy,
        "approx_kl": approx_kl(log_prob_t, old_log_prob_t),
        "clip_fraction": clip_fraction(log_prob_t, old_log_prob_t, clip_range),
    }
