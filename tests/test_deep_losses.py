"""The deep losses against hand-computed numbers, closed forms and today's agents' numbers.

Each expected value is a few lines of arithmetic in the test (as rlax tests its losses).
The last section checks that each function gives the numbers the current DQN, A2C and
PPO code computes in place, on fixed inputs, so that the agents can call them instead.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402

from markovrl.bellman import q_learning_target  # noqa: E402
from markovrl.deep import losses as L  # noqa: E402
from markovrl.errors import ConfigError  # noqa: E402

GAMMA = 0.9


def _same(a: Any, b: Any) -> bool:
    pairs = zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True)
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in pairs)


# --------------------------------------------------------------------------- DQN TD loss
def test_terminated_drops_the_bootstrap_and_truncated_keeps_it() -> None:
    # two transitions into the same s' with Q(s', .) = (3, 4), both rewarded 1: the first
    # ends in a terminal state, the second is cut by a time limit (terminated = 0)
    terminated = np.array([1.0, 0.0])
    discount_t = GAMMA * (1.0 - terminated)
    y = q_learning_target(np.array([1.0, 1.0]), discount_t, np.array([[3.0, 4.0], [3.0, 4.0]]))
    q_tm1 = np.array([[1.0, 2.0], [0.5, -1.0]])
    a_tm1 = np.array([1, 0])
    # y = (1 + 0, 1 + 0.9 * 4) = (1, 4.6); Q(s, a) = (2, 0.5); delta = (-1, 4.1)
    loss, delta = L.td_loss(q_tm1, a_tm1, y, loss="squared")
    np.testing.assert_allclose(delta, [-1.0, 4.1])
    assert float(loss) == pytest.approx((1.0 + 4.1**2) / 2)  # 8.905
    # Huber: 0.5 * 1^2 at the knee, 4.1 - 0.5 beyond it
    loss, _ = L.td_loss(q_tm1, a_tm1, y, loss="huber")
    assert float(loss) == pytest.approx((0.5 + 3.6) / 2)  # 2.05


@pytest.mark.parametrize(
    ("x", "squared", "huber"),
    [
        (0.5, 0.25, 0.125),  # inside the knee: huber = x^2 / 2
        (-0.5, 0.25, 0.125),
        (1.0, 1.0, 0.5),  # at the knee both pieces agree
        (3.0, 9.0, 2.5),  # beyond: |x| - 1/2
        (-3.0, 9.0, 2.5),
    ],
)
def test_squared_and_huber_on_both_sides_of_the_knee(
    x: float, squared: float, huber: float
) -> None:
    q_tm1, a_tm1, y = np.array([[0.0, 0.0]]), np.array([0]), np.array([x])
    assert float(L.td_loss(q_tm1, a_tm1, y, loss="squared")[0]) == pytest.approx(squared)
    assert float(L.td_loss(q_tm1, a_tm1, y, loss="huber")[0]) == pytest.approx(huber)


def test_huber_delta_moves_the_knee() -> None:
    # delta = 2: 1 is inside (1/2), 3 beyond (2 * (3 - 2/2) = 4)
    np.testing.assert_allclose(L.huber_loss(np.array([1.0, 3.0, -3.0]), 2.0), [0.5, 4.0, 4.0])


def test_huber_loss_is_optaxs_with_the_gradient_clipped() -> None:
    import optax

    x = jnp.array([-3.0, -1.0, -0.25, 0.0, 0.5, 1.0, 2.0], jnp.float32)
    np.testing.assert_array_equal(L.huber_loss(x), optax.huber_loss(x, delta=1.0))
    # d/dx: x inside [-1, 1] (the knee included, counted once), sign(x) beyond
    g = jax.grad(lambda x: L.huber_loss(x).sum())(x)
    np.testing.assert_array_equal(g, [-1.0, -1.0, -0.25, 0.0, 0.5, 1.0, 1.0])


def test_importance_weights_scale_each_transition() -> None:
    q_tm1 = np.array([[0.0, 1.0], [2.0, 0.0]])
    y = np.array([2.0, 0.0])  # delta = (2 - 1, 0 - 2) = (1, -2)
    w = np.array([0.5, 2.0])
    loss, delta = L.td_loss(q_tm1, np.array([1, 0]), y, loss="squared", weights=w)
    np.testing.assert_allclose(delta, [1.0, -2.0])
    assert float(loss) == pytest.approx((0.5 * 1.0 + 2.0 * 4.0) / 2)  # 4.25
    loss, _ = L.td_loss(q_tm1, np.array([1, 0]), y, loss="huber", weights=w)
    assert float(loss) == pytest.approx((0.5 * 0.5 + 2.0 * 1.5) / 2)  # 1.625


def test_no_weights_are_weights_of_one() -> None:
    q_tm1, a_tm1, y = np.array([[0.0, 1.0], [2.0, 0.0]]), np.array([1, 0]), np.array([3.0, -1.0])
    ones = L.td_loss(q_tm1, a_tm1, y, weights=np.ones(2))
    assert _same(L.td_loss(q_tm1, a_tm1, y), ones)


def test_unknown_loss_kind_is_refused() -> None:
    with pytest.raises(ConfigError, match="'l1'"):
        L.td_loss(np.zeros((1, 2)), np.array([0]), np.zeros(1), loss="l1")  # type: ignore[arg-type]


def test_td_loss_gradient_by_hand() -> None:
    q_tm1 = jnp.array([[1.0, 2.0, 0.0], [0.0, 0.0, 0.5]])
    a_tm1 = jnp.array([1, 2])
    y = jnp.array([2.5, 0.0])  # delta = (0.5, -0.5): inside Huber's knee, 0.5 delta^2
    delta = np.array([0.5, -0.5])
    batch = 2

    def f(kind: str) -> Any:
        return jax.grad(lambda q, t: L.td_loss(q, a_tm1, t, loss=kind)[0], argnums=(0, 1))

    g_q, g_y = f("huber")(q_tm1, y)
    expected = np.zeros((2, 3))
    expected[0, 1], expected[1, 2] = -delta / batch  # d/dq (0.5 delta^2) = -delta, per row
    np.testing.assert_allclose(g_q, expected)
    np.testing.assert_array_equal(g_y, [0.0, 0.0])  # the target is a constant
    g_q, _ = f("squared")(q_tm1, y)
    np.testing.assert_allclose(g_q, 2 * expected)  # d/dq delta^2 = -2 delta
    # beyond the knee the gradient is clipped to -sign(delta) (Mnih et al. 2015)
    g_q, _ = f("huber")(q_tm1, jnp.array([12.0, -7.0]))
    expected[0, 1], expected[1, 2] = -1.0 / batch, 1.0 / batch
    np.testing.assert_allclose(g_q, expected)


def test_double_dqn_online_selects_and_target_evaluates() -> None:
    q_t_online = np.array([[1.0, 5.0, 2.0], [0.0, 1.0, 2.0]])  # argmax: 1, 2
    q_t_target = np.array([[7.0, 3.0, 4.0], [9.0, 8.0, -1.0]])  # argmax: 0, 0
    r_t = np.array([1.0, 1.0])
    discount_t = np.array([0.5, 0.0])  # the second transition terminates
    y = L.double_dqn_target(r_t, discount_t, q_t_target, q_t_online)
    np.testing.assert_allclose(y, [1.0 + 0.5 * 3.0, 1.0])  # Q_target(s', 1) = 3, not max 7
    np.testing.assert_allclose(q_learning_target(r_t, discount_t, q_t_target), [4.5, 1.0])


# --------------------------------------------------------------------------- target updates
def _trees() -> tuple[dict[str, Any], dict[str, Any]]:
    target = {"w": np.array([1.0, 2.0]), "head": {"b": np.array([4.0])}}
    online = {"w": np.array([3.0, 6.0]), "head": {"b": np.array([0.0])}}
    return target, online


def test_hard_update_copies_theta() -> None:
    _, online = _trees()
    new = L.hard_update(online)
    np.testing.assert_array_equal(new["w"], [3.0, 6.0])
    online["w"][0] = -1.0  # theta moves on; theta^- keeps the copy
    assert new["w"][0] == 3.0


def test_polyak_update_by_hand() -> None:
    target, online = _trees()
    new = L.polyak_update(target, online, 0.25)
    # 0.25 * 3 + 0.75 * 1, 0.25 * 6 + 0.75 * 2, 0.25 * 0 + 0.75 * 4
    np.testing.assert_allclose(new["w"], [1.5, 3.0])
    np.testing.assert_allclose(new["head"]["b"], [3.0])
    target["w"][0] = np.inf  # tau = 1 is the hard update: no 0 * inf
    np.testing.assert_array_equal(L.polyak_update(target, online, 1.0)["w"], [3.0, 6.0])
    with pytest.raises(ConfigError, match=r"1\.5"):
        L.polyak_update(target, online, 1.5)


def test_target_updates_under_jit() -> None:
    target = {"w": jnp.array([1.0, 2.0])}
    online = {"w": jnp.array([3.0, 6.0])}
    new = jax.jit(L.polyak_update, static_argnums=2)(target, online, 0.5)
    np.testing.assert_allclose(new["w"], [2.0, 4.0])
    tau = jnp.float32(0.5)  # a traced tau takes the formula
    np.testing.assert_allclose(jax.jit(L.polyak_update)(target, online, tau)["w"], [2.0, 4.0])
    np.testing.assert_array_equal(jax.jit(L.hard_update)(online)["w"], [3.0, 6.0])


# --------------------------------------------------------------------------- distributions
def test_categorical_log_prob_and_entropy_closed_forms() -> None:
    logits = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    z = math.exp(1) + math.exp(2) + math.exp(3)
    lp = L.categorical_log_prob(logits, np.array([2, 0]))
    np.testing.assert_allclose(lp, [3.0 - math.log(z), -math.log(3.0)])
    both = L.categorical_log_prob_and_entropy(logits, np.array([2, 0]))
    np.testing.assert_array_equal(both[0], lp)
    np.testing.assert_array_equal(both[1], L.categorical_entropy(logits))
    # pi = (1/2, 1/4, 1/4): H = 1/2 ln 2 + 2 * 1/4 ln 4 = 1.5 ln 2; uniform over 3: ln 3
    h = L.categorical_entropy(np.log(np.array([[0.5, 0.25, 0.25], [1 / 3, 1 / 3, 1 / 3]])))
    np.testing.assert_allclose(h, [1.5 * math.log(2.0), math.log(3.0)])
    # shifting the logits changes nothing; a large logit does not overflow
    big = L.categorical_log_prob(np.array([[1001.0, 1002.0, 1003.0]]), np.array([2]))
    np.testing.assert_allclose(big, [3.0 - math.log(z)])


def test_gaussian_log_prob_and_entropy_closed_forms() -> None:
    mean = np.array([[1.0, 0.0]])
    log_std = np.array([math.log(2.0), 0.0])  # std (2, 1)
    a = np.array([[2.0, -1.0]])
    # log N(2; 1, 2^2) + log N(-1; 0, 1) = (-(1/2)^2 / 2 - ln 2 - ln(2 pi) / 2) + (-1/2 - ln(2 pi) / 2)
    expected = -0.125 - math.log(2.0) - 0.5 - math.log(2 * math.pi)
    np.testing.assert_allclose(L.gaussian_log_prob(mean, log_std, a), [expected])
    # H = sum_i ln(sigma_i sqrt(2 pi e)) = ln 2 + ln(2 pi e)
    np.testing.assert_allclose(
        L.gaussian_entropy(log_std), math.log(2.0) + math.log(2 * math.pi * math.e)
    )


# --------------------------------------------------------------------------- PPO and A2C
@pytest.mark.parametrize(
    ("advantage", "ratio", "loss", "grad"),
    [
        # A > 0: the gain of raising rho is cut above 1 + eps, kept below 1 - eps
        (1.0, 1.5, -1.2, 0.0),  # min(1.5, 1.2) = 1.2: clipped, no gradient
        (1.0, 0.5, -0.5, -0.5),  # min(0.5, 0.8) = 0.5: d(-rho A)/d log pi = -rho A
        # A < 0: the penalty is cut below 1 - eps, kept above 1 + eps
        (-1.0, 1.5, 1.5, 1.5),  # min(-1.5, -1.2) = -1.5
        (-1.0, 0.5, 0.8, 0.0),  # min(-0.5, -0.8) = -0.8: clipped
        (2.0, 1.1, -2.2, -2.2),  # inside the clip range: the plain surrogate
    ],
)
def test_ppo_clip_on_both_sides(advantage: float, ratio: float, loss: float, grad: float) -> None:
    old = np.array([-1.0])
    logp = old + math.log(ratio)
    adv = np.array([advantage])
    assert float(L.clipped_surrogate_loss(logp, old, adv, 0.2)) == pytest.approx(loss)
    g = jax.grad(lambda lp: L.clipped_surrogate_loss(lp, jnp.asarray(old), adv, 0.2))(
        jnp.asarray(logp, jnp.float32)
    )
    np.testing.assert_allclose(g, [grad], rtol=1e-6, atol=1e-7)


def test_ppo_diagnostics() -> None:
    old = np.zeros(4)
    logp = np.log(np.array([1.5, 0.5, 1.1, 2.0]))
    assert float(L.clip_fraction(logp, old, 0.2)) == 0.75  # 1.5, 0.5 and 2.0 are outside
    # (rho - 1) - ln rho per row: 0.5 - ln 1.5, -0.5 + ln 2, 0.1 - ln 1.1, 1 - ln 2
    kl = (0.5 - math.log(1.5) - 0.5 + math.log(2.0) + 0.1 - math.log(1.1) + 1 - math.log(2.0)) / 4
    assert float(L.approx_kl(logp, old)) == pytest.approx(kl)
    assert float(L.approx_kl(old, old)) == 0.0


def test_value_clip() -> None:
    old_v, eps = np.array([1.0, 1.0, 1.0]), 0.5
    v = np.array([2.0, 1.2, 2.0])
    g = np.array([3.0, 3.0, 0.0])
    # row 0: V_clip = 1.5, max((3-2)^2, (3-1.5)^2) = 2.25 (the clip holds V back)
    # row 1: inside, V_clip = V: (3-1.2)^2 = 3.24
    # row 2: V_clip = 1.5, max((0-2)^2, (0-1.5)^2) = 4 (moving away is not clipped)
    assert float(L.clipped_value_loss(v, old_v, g, eps)) == pytest.approx((2.25 + 3.24 + 4.0) / 3)
    assert float(L.value_loss(v, g)) == pytest.approx((1.0 + 3.24 + 4.0) / 3)


def test_a2c_loss_by_hand() -> None:
    logp, adv = np.array([-1.0, -2.0]), np.array([2.0, 1.0])
    v, g, ent = np.array([0.5, 1.0]), np.array([1.5, 0.0]), np.array([1.0, 0.5])
    loss, terms = L.a2c_loss(logp, ent, v, adv, g, vf_coef=0.5, ent_coef=0.01)
    # pg = -mean(2 * -1, 1 * -2) = 2; value = mean(1, 1) = 1; entropy = 0.75
    assert float(terms["policy_loss"]) == pytest.approx(2.0)
    assert float(terms["value_loss"]) == pytest.approx(1.0)
    assert float(terms["entropy"]) == pytest.approx(0.75)
    assert float(loss) == pytest.approx(2.0 + 0.5 * 1.0 - 0.01 * 0.75)
    # d/d log pi = -A / B; d/dV = vf_coef * -2 (G - V) / B; d/dH = -ent_coef / B; A is constant
    f = lambda *x: L.a2c_loss(*x, vf_coef=0.5, ent_coef=0.01)[0]  # noqa: E731
    g_lp, g_ent, g_v, g_adv = jax.grad(f, argnums=(0, 1, 2, 3))(
        *(jnp.asarray(x, jnp.float32) for x in (logp, ent, v, adv, g))
    )
    np.testing.assert_allclose(g_lp, [-1.0, -0.5])
    np.testing.assert_allclose(g_ent, [-0.005, -0.005])
    np.testing.assert_allclose(g_v, [-0.5, 0.5])
    np.testing.assert_array_equal(g_adv, [0.0, 0.0])


def test_ppo_loss_by_hand() -> None:
    old = np.zeros(2)
    logp = np.log(np.array([1.5, 1.0]))
    adv, ent = np.array([1.0, -1.0]), np.array([0.4, 0.6])
    v, old_v, g = np.array([2.0, 0.0]), np.array([1.0, 0.0]), np.array([3.0, 1.0])
    loss, terms = L.ppo_loss(
        logp, old, ent, v, old_v, adv, g, clip_range=0.2, vf_coef=0.5, ent_coef=0.1,
        clip_range_vf=0.5,
    )  # fmt: skip
    # surrogate: -mean(min(1.5, 1.2), -1) = -(1.2 - 1) / 2 = -0.1
    # values: mean(max(1, 2.25), 1) = 1.625; entropy 0.5
    assert float(terms["policy_loss"]) == pytest.approx(-0.1)
    assert float(terms["value_loss"]) == pytest.approx(1.625)
    assert float(terms["clip_fraction"]) == 0.5
    assert float(terms["approx_kl"]) == pytest.approx((0.5 - math.log(1.5)) / 2)
    assert float(loss) == pytest.approx(-0.1 + 0.5 * 1.625 - 0.1 * 0.5)
    _, terms = L.ppo_loss(logp, old, ent, v, old_v, adv, g)  # no value clip
    assert float(terms["value_loss"]) == pytest.approx(1.0)


def test_normalize_advantages() -> None:
    s = math.sqrt(2.0 / 3.0)  # std of (1, 2, 3)
    np.testing.assert_allclose(
        L.normalize_advantages(np.array([1.0, 2.0, 3.0])), [-1 / s, 0.0, 1 / s], rtol=1e-7
    )


# --------------------------------------------------------------------------- numpy and JAX
_RNG = np.random.default_rng(0)
_B, _N = 5, 3
_Q = _RNG.normal(size=(_B, _N))
_A = _RNG.integers(0, _N, size=_B)
_V = _RNG.normal(size=_B)
_LOGP = _RNG.normal(size=_B) * 0.3 - 1.0

CASES: dict[str, tuple[Any, tuple[Any, ...]]] = {
    "td_loss": (lambda q, a, y, w: L.td_loss(q, a, y, weights=w), (_Q, _A, _V, _V**2)),
    "td_loss_squared": (lambda q, a, y: L.td_loss(q, a, y, loss="squared"), (_Q, _A, _V)),
    "double_dqn_target": (L.double_dqn_target, (_V, _V**2, _Q, _Q[::-1])),
    "polyak_update": (lambda t, p: L.polyak_update(t, p, 0.3), ({"w": _Q}, {"w": _Q + 1})),
    "hard_update": (L.hard_update, ({"w": _Q},)),
    "categorical_log_prob": (L.categorical_log_prob, (_Q, _A)),
    "categorical_entropy": (L.categorical_entropy, (_Q,)),
    "categorical_log_prob_and_entropy": (L.categorical_log_prob_and_entropy, (_Q, _A)),
    "huber_loss": (L.huber_loss, (_V * 2,)),
    "gaussian_log_prob": (L.gaussian_log_prob, (_Q, _Q[0], _Q[::-1])),
    "gaussian_entropy": (L.gaussian_entropy, (_Q,)),
    "normalize_advantages": (L.normalize_advantages, (_V,)),
    "a2c_loss": (L.a2c_loss, (_LOGP, _V**2, _V, _V[::-1], _V + 1)),
    "ppo_loss": (
        lambda *x: L.ppo_loss(*x, clip_range_vf=0.2),
        (_LOGP, _LOGP[::-1], _V**2, _V, _V[::-1], _V + 1, _V - 1),
    ),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_numpy_in_numpy_out_and_jax_jit_agree(name: str) -> None:
    fn, args = CASES[name]
    out_np = fn(*args)
    for leaf in jax.tree_util.tree_leaves(out_np):
        assert not isinstance(leaf, jax.Array), f"{name} turned numpy input into a JAX array"
    to_jax = lambda x: jnp.asarray(x, jnp.int32 if x.dtype.kind == "i" else jnp.float32)  # noqa: E731
    out_jit = jax.jit(fn)(*jax.tree_util.tree_map(to_jax, args))
    for a, b in zip(
        jax.tree_util.tree_leaves(out_np), jax.tree_util.tree_leaves(out_jit), strict=True
    ):
        np.testing.assert_allclose(np.asarray(b), a, rtol=1e-5, atol=1e-6)


# --------------------------------------------------------------------------- today's agents
# The agents' compiled updates against the same step assembled here from the functions
# above: a check of the wiring (which network gives the target, where the gradient stops,
# which values the value clip is around), on fixed inputs.
def _replay_sample(rng: np.random.Generator, batch: int) -> Any:
    from markovrl.deep.replay import ReplaySample

    f32 = np.float32
    return ReplaySample(
        obs=rng.normal(size=(1, batch, 4)).astype(f32),
        actions=rng.integers(0, 3, size=(1, batch)),
        rewards=(rng.normal(size=(1, batch)) * 3).astype(f32),
        discounts=(0.99 * (rng.random((1, batch)) > 0.3)).astype(f32),  # some terminated
        next_obs=rng.normal(size=(1, batch, 4)).astype(f32),
        weights=rng.uniform(0.2, 1.0, size=(1, batch)).astype(f32),
        indices=np.arange(batch)[None],
    )


@pytest.mark.parametrize(("kind", "double", "tau"), [("huber", False, 0.5), ("squared", True, 1.0)])
def test_td_loss_and_target_updates_equal_dqns(kind: str, double: bool, tau: float) -> None:
    import optax

    from markovrl.deep.dqn_update import functions as _functions  # the update's factory
    from markovrl.deep.networks import QNetwork, q_forward

    net = QNetwork(n_actions=3, features=(8, 8))
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 4)))
    target = jax.tree_util.tree_map(lambda p: p + 0.1, params)
    fns = _functions(net, 0, kind, double, True, True, 1, tau, "adam", 1e-3, 10.0)
    opt = fns["opt"]
    b = _replay_sample(np.random.default_rng(1), 16)
    state = (params, target, opt.init(params), jnp.int32(0))
    (params_1, target_1, _, _), (loss, delta) = fns["train_phase"](state, b)

    @jax.jit
    def update(params: Any, target: Any, opt_state: Any, b: Any) -> Any:
        s = jax.tree_util.tree_map(lambda x: x[0], b)
        q = lambda p, x: q_forward(net, p, x)  # noqa: E731

        def loss_fn(params: Any) -> Any:
            q_t = q(target, s.next_obs)
            if double:
                y = L.double_dqn_target(s.rewards, s.discounts, q_t, q(params, s.next_obs))
            else:
                y = q_learning_target(s.rewards, s.discounts, q_t)
            return L.td_loss(q(params, s.obs), s.actions, y, loss=kind, weights=s.weights)

        (loss, delta), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
        updates, _ = opt.update(grads, opt_state, params)
        params = optax.apply_updates(params, updates)
        return loss, delta, params, L.polyak_update(target, params, tau)

    my_loss, my_delta, my_params, my_target = update(params, target, opt.init(params), b)
    np.testing.assert_array_equal(my_delta, delta[0])
    assert _same(my_params, params_1)  # the gradient, through the same optimiser step
    assert _same(my_target, target_1)
    # the reported loss can differ in its last bit: XLA fuses the mean with the rest of
    # the compiled update, which differs between the two programs
    np.testing.assert_array_max_ulp(np.asarray(my_loss), np.asarray(loss[0]), maxulp=1)


def _rollout_batch(env: Any, discrete: bool, n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(2)
    f32 = np.float32
    shape = () if discrete else env.action_space.shape
    return {
        "obs": rng.normal(size=(n, *env.observation_space.shape)).astype(f32),
        "actions": (
            rng.integers(0, env.action_space.n, size=n)
            if discrete
            else rng.normal(size=(n, *shape))
        ).astype(f32),
        "log_probs": (rng.normal(size=n) * 0.3 - 1.0).astype(f32),
        "values": rng.normal(size=n).astype(f32),
        "advantages": rng.normal(size=n).astype(f32),
        "returns": rng.normal(size=n).astype(f32),
    }


def _policy_terms(agent: Any, params: Any, obs: Any, actions: Any) -> tuple[Any, Any, Any]:
    from markovrl.deep.networks import forward

    out, value = forward(agent.net, params, obs)
    if agent.discrete:
        return (*L.categorical_log_prob_and_entropy(out, actions), value)
    logp = L.gaussian_log_prob(out, params["log_std"], actions)
    return logp, jnp.broadcast_to(L.gaussian_entropy(params["log_std"]), logp.shape), value


@pytest.mark.parametrize(
    ("algo", "env_id"), [("a2c", "CartPole-v1"), ("ppo", "CartPole-v1"), ("ppo", "Pendulum-v1")]
)
def test_a2c_and_ppo_losses_equal_the_agents_bit_for_bit(algo: str, env_id: str) -> None:
    import gymnasium

    from markovrl.deep.a2c import A2C, A2CConfig
    from markovrl.deep.ppo import PPO, PPOConfig

    env = gymnasium.make(env_id)
    if algo == "a2c":
        agent: Any = A2C(
            env, A2CConfig(n_envs=2, n_steps=8, ent_coef=0.01, normalize_advantage=True)
        )
        extra: dict[str, Any] = {}
    else:  # one epoch, one minibatch: the update's metrics are the loss at theta
        cfg = PPOConfig(
            n_envs=2, n_steps=8, batch_size=16, n_epochs=1, ent_coef=0.01, clip_range_vf=0.3
        )
        agent = PPO(env, cfg)
        extra = {"clip_range": np.float32(0.2)}
    cfg = agent.config
    b = _rollout_batch(env, agent.discrete, 16)
    lr = np.float32(1e-3)
    theta, opt_state = agent._theta, agent.opt_state
    theta_1, _, _, metrics = agent._train_step(theta, opt_state, agent._key, b, lr, extra)

    @jax.jit
    def update(theta: Any, opt_state: Any, b: Any, extra: Any) -> Any:
        def loss_fn(theta: Any) -> Any:
            logp, ent, v = _policy_terms(agent, agent._flat.unravel(theta), b["obs"], b["actions"])
            adv = L.normalize_advantages(b["advantages"])
            if algo == "a2c":
                return L.a2c_loss(
                    logp, ent, v, adv, b["returns"], vf_coef=cfg.vf_coef, ent_coef=cfg.ent_coef
                )
            return L.ppo_loss(
                logp, b["log_probs"], ent, v, b["values"], adv, b["returns"],
                clip_range=extra["clip_range"], vf_coef=cfg.vf_coef, ent_coef=cfg.ent_coef,
                clip_range_vf=cfg.clip_range_vf,
            )  # fmt: skip

        (loss, terms), grads = jax.value_and_grad(loss_fn, has_aux=True)(theta)
        updates, _ = agent.tx.update(grads, opt_state, theta)
        return theta - lr * updates, {**terms, "loss": loss}

    my_theta, my_metrics = update(theta, opt_state, b, extra)
    assert _same(my_theta, theta_1)
    for k, v in my_metrics.items():
        np.testing.assert_array_equal(v, metrics[k], err_msg=k)
    if algo == "ppo":
        assert 0.0 < float(metrics["clip_fraction"]) < 1.0  # both sides of the clip occur
