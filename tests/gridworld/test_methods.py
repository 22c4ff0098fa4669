"""The MiniGrid training families: each objective on hand-made weights against its
formula written out in numpy, the registry's checks, and the splits' data handling
(sample splitting is unbiased on an exact bandit; reuse is not)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biris.errors import InputError
from biris.gridworld.cell import Method, sweep_methods
from biris.gridworld.methods import Family, TrainInputs, families, get_family, register_family

RNG = np.random.default_rng(0)
M, U, A = 12, 3, 4
LOG_W = RNG.normal(0.0, 0.8, M).astype(np.float32)
RETURNS = RNG.uniform(0.0, 1.0, M).astype(np.float32)
MASK = np.arange(M) < 10  # the last two are padding
COUNTS = RNG.integers(0, 4, (M, U, A)).astype(np.float32)
LOGP = np.log(RNG.dirichlet(np.ones(A), U)).astype(np.float32)
LOGP_REF = np.log(RNG.dirichlet(np.ones(A), U)).astype(np.float32)


def inputs(log_w=LOG_W, returns=RETURNS) -> TrainInputs:
    return TrainInputs(
        jnp.asarray(log_w), jnp.asarray(returns), jnp.asarray(MASK), COUNTS, LOGP, LOGP_REF
    )


def estimate_np(estimator: str, v: np.ndarray, r: np.ndarray) -> float:
    v, r = v[MASK].astype(np.float64), r[MASK].astype(np.float64)
    return float(np.mean(v * r) if estimator == "is" else np.sum(v * r) / np.sum(v))


def loss(family: str, estimator: str, coef: float, x: TrainInputs | None = None) -> float:
    return float(get_family(family).loss(x or inputs(), estimator, jnp.float32(coef)))


@pytest.mark.parametrize("estimator", ["is", "wis"])
def test_biris_objective(estimator):
    w = np.exp(LOG_W.astype(np.float64))
    direct = -estimate_np(estimator, w, RETURNS) + 0.3 * np.mean(np.abs(1 - w[MASK]))
    np.testing.assert_allclose(loss("biris", estimator, 0.3), direct, rtol=1e-5)


@pytest.mark.parametrize("estimator", ["is", "wis"])
@pytest.mark.parametrize("eps", [0.1, 0.2, 0.3])
def test_ppo_clip_objective(estimator, eps):
    w = np.exp(LOG_W.astype(np.float64))
    signed = RETURNS - 0.4  # some returns negative: the min picks the other end there
    surrogate = np.minimum(w * signed, np.clip(w, 1 - eps, 1 + eps) * signed)
    if estimator == "is":
        direct = -np.mean(surrogate[MASK])
    else:  # the WIS form normalises by the clipped weights v = surrogate / R
        v = surrogate / signed
        direct = -np.sum(surrogate[MASK]) / np.sum(v[MASK])
    got = loss("ppo-clip", estimator, eps, inputs(returns=signed.astype(np.float32)))
    np.testing.assert_allclose(got, direct, rtol=1e-5)


def test_ppo_clip_stops_the_gradient_past_the_clip():
    """A trajectory with R > 0 and w > 1 + eps adds nothing to the gradient (PPO's point)."""
    log_w = np.array([0.5, -0.5, 0.01], np.float32)  # w = 1.65, 0.61, 1.01
    x = TrainInputs(jnp.asarray(log_w), jnp.ones(3), jnp.ones(3, bool), COUNTS[:3], LOGP, LOGP_REF)
    grad = jax.grad(lambda lw: get_family("ppo-clip").loss(x._replace(log_w=lw), "is", 0.2))(
        jnp.asarray(log_w)
    )
    assert grad[0] == 0.0 and grad[1] != 0.0 and grad[2] != 0.0


def test_ppo_clip_never_overflows():
    huge = np.full(M, 400.0, np.float32)  # w = e^400: inf in float32
    value = loss("ppo-clip", "is", 0.2, inputs(log_w=huge))
    np.testing.assert_allclose(value, -1.2 * np.mean(RETURNS[MASK]), rtol=1e-5)


@pytest.mark.parametrize("estimator", ["is", "wis"])
@pytest.mark.parametrize("c", [1.0, 2.0, 5.0])
def test_truncated_objective(estimator, c):
    v = np.minimum(np.exp(LOG_W.astype(np.float64)), c)
    direct = -estimate_np(estimator, v, RETURNS)
    np.testing.assert_allclose(loss("truncated", estimator, c), direct, rtol=1e-5)


@pytest.mark.parametrize("estimator", ["is", "wis"])
@pytest.mark.parametrize("beta", [0.01, 0.1, 1.0, 10.0])
def test_kl_objective(estimator, beta):
    w = np.exp(LOG_W.astype(np.float64))
    p_ref, lp, lr = np.exp(LOGP_REF), LOGP.astype(np.float64), LOGP_REF.astype(np.float64)
    kl_u = np.sum(p_ref * (lr - lp), axis=1)
    visits = COUNTS[MASK].sum(axis=(0, 2))
    direct = -estimate_np(estimator, w, RETURNS) + beta * np.sum(visits * kl_u) / visits.sum()
    np.testing.assert_allclose(loss("kl", estimator, beta), direct, rtol=1e-5)


def test_kl_is_zero_at_the_behaviour_policy():
    x = inputs()._replace(logp_u=jnp.asarray(LOGP_REF))
    base = loss("biris", "is", 0.0, x)
    np.testing.assert_allclose(loss("kl", "is", 10.0, x), base, rtol=1e-6)


@pytest.mark.parametrize("family", ["split", "cross-fit"])
def test_splitting_trains_on_the_plain_estimate(family):
    w = np.exp(LOG_W.astype(np.float64))
    np.testing.assert_allclose(loss(family, "wis", 0.0), -estimate_np("wis", w, RETURNS), rtol=1e-5)


def test_specs_name_methods_and_bad_ones_are_refused():
    m = Method.from_spec("ppo-clip:0.2", "wis", 1e-4, 20)
    assert (m.name, m.family, m.coef, m.alpha, m.split) == (
        "WIS+PPO-clip eps=0.2",
        "ppo-clip",
        0.2,
        0.0,
        "none",
    )
    assert Method.from_spec("cross-fit", "is", 1e-4, 20).split == "cross"
    assert {"biris", "ppo-clip", "kl", "truncated", "split", "cross-fit"} <= set(families())
    with pytest.raises(InputError, match="unknown method family 'ppo'; registered: "):
        Method.from_spec("ppo:0.2", "is", 1e-4, 20)
    with pytest.raises(InputError, match=r"eps must be in \(0, 1\), got 1.5"):
        Method.from_spec("ppo-clip:1.5", "is", 1e-4, 20)
    with pytest.raises(InputError, match="coefficient 'x' is not a number"):
        Method.from_spec("kl:x", "is", 1e-4, 20)
    with pytest.raises(InputError, match="takes no coefficient"):
        Method.from_spec("split:0.5", "is", 1e-4, 20)
    with pytest.raises(InputError, match="two recipes are named 'IS\\+KL b=1'"):
        sweep_methods(("is",), (), (), (), 1e-4, 20, remedies=("kl:1", "kl:1.0"))


def test_a_family_of_ones_own_trains_and_splits_judge_on_the_held_out_half():
    """A new family is one registration: the harness trains it with no edit. With no
    gradient step the policy is pi_hat (w = 1), so a split method's J_hat is the held-out
    half's mean return, and cross-fitting averages the two halves' (and both policies'
    exact J)."""
    from biris.gridworld.harness import prepare_cell, run_cell

    def half_loss(x, estimator, coef):
        return get_family("biris").loss(x, estimator, coef) * 0.5

    register_family(Family(name="test-half", loss=half_loss, label="{E} half a={coef:g}", coef="a"))
    with pytest.raises(InputError, match="already registered"):
        register_family(Family(name="test-half", loss=half_loss, label="other"))
    m, seeds, task = 7, (0, 1, 2), "MiniGrid-Empty-5x5-v0"
    methods = [
        Method("split", "is", 0.0, 1e-4, 0, family="split"),
        Method("cross", "wis", 0.0, 1e-4, 0, family="cross-fit"),
        Method("all", "is", 0.0, 1e-4, 0),
        Method.from_spec("test-half:0.1", "is", 1e-4, 2),
    ]
    cell = run_cell(task, m, seeds, methods)
    returns = np.asarray(prepare_cell(task, seeds, m).returns, np.float64)
    first, second = returns[:, : m // 2].mean(axis=1), returns[:, m // 2 : m].mean(axis=1)
    np.testing.assert_allclose(cell.j_hat[0], second, rtol=1e-5)
    np.testing.assert_allclose(cell.j_hat[1], (first + second) / 2, rtol=1e-5)
    np.testing.assert_allclose(cell.j_hat[2], returns[:, :m].mean(axis=1), rtol=1e-5)
    np.testing.assert_allclose(cell.j[:3], np.broadcast_to(cell.j_behavior, (3, 3)), rtol=1e-5)
    assert cell.methods[3].name == "IS half a=0.1" and np.isfinite(cell.j[3]).all()
    assert not np.allclose(cell.j[3], cell.j_behavior)  # it trained


# ---- an exact bandit: splitting's estimate is unbiased, reuse's is not ----------------

K, DRAWS, PULLS = 5, 4000, 20
ARM_REWARD = np.linspace(0.1, 0.9, K).astype(np.float32)


def _bandit_bias(train_mask: np.ndarray, judge_mask: np.ndarray) -> tuple[float, float]:
    """Mean and standard error of J_hat - J over DRAWS buffers of a K-armed bandit with
    deterministic rewards, pi_hat uniform, the policy's logits trained by 30 plain
    gradient steps on the ``split`` family's objective over ``train_mask`` and judged by
    IS over ``judge_mask``."""
    from biris.gridworld.methods import estimate

    key = jax.random.key(0)
    arms = jax.random.randint(key, (DRAWS, PULLS), 0, K)
    counts = jax.nn.one_hot(arms, K)[:, :, None, :]  # (draws, m, U=1, A)
    returns = jnp.asarray(ARM_REWARD)[arms]
    log_ref = jnp.full((1, K), -jnp.log(K))
    fam = get_family("split")

    def judged(counts, returns):
        def objective(logits, mask):
            logp = jax.nn.log_softmax(logits)[None]
            log_w = jnp.einsum("mua,ua->m", counts, logp - log_ref)
            x = TrainInputs(log_w, returns, mask, counts, logp, log_ref)
            return fam.loss(x, "is", 0.0), log_w

        def step(logits, _):
            return logits - 5.0 * jax.grad(lambda z: objective(z, train_mask)[0])(logits), None

        logits = jax.lax.scan(step, jnp.zeros(K), None, length=30)[0]
        log_w = objective(logits, train_mask)[1]
        j_hat = estimate("is", log_w, returns, judge_mask)
        j = jnp.sum(jax.nn.softmax(logits) * ARM_REWARD)
        return j_hat - j

    diff = np.asarray(jax.jit(jax.vmap(judged))(counts, returns), np.float64)
    return float(diff.mean()), float(diff.std(ddof=1) / np.sqrt(DRAWS))


def test_sample_splitting_is_unbiased_on_an_exact_bandit_and_reuse_is_not():
    import biris.gridworld.harness as h

    masks = {k: np.asarray(v) for k, v in h._split_masks(PULLS, PULLS).items()}
    mean, se = _bandit_bias(masks["A"], masks["B"])
    assert abs(mean) < 3.5 * se, (mean, se)  # unbiased: within its noise of 0
    reuse_mean, reuse_se = _bandit_bias(masks["all"], masks["all"])
    assert reuse_mean > 10 * reuse_se, (reuse_mean, reuse_se)  # the reuse bias, clearly
