"""Definition 2 and Theorems 5-6: brute force over ordered buffers and index sequences,
closed forms, Monte Carlo, and the command line."""

import itertools
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import softmax

from biris.cli import main
from biris.cli.theory import StabilityCommand
from biris.theory.enumeration import Bandit
from biris.theory.spg import OffPolicySPG, biris_constraint, pg_step, simulate_reuse_error
from biris.theory.stability import measure, stability, theorem6_bound, theorem6_constants

# its module fixtures are built once: every test of the file on one xdist worker
pytestmark = pytest.mark.xdist_group("stability")

INF = math.inf


@pytest.fixture(scope="module")
def shipped():
    """The setting `biris theory stability` runs by default."""
    cmd = StabilityCommand()
    return stability(
        m=cmd.m, arm_means=cmd.arm_means, step_sizes=cmd.step_sizes, steps=cmd.steps, M_values=cmd.M
    )


def brute_mean_policy(algo: OffPolicySPG, buffer) -> np.ndarray:
    """E_O[pi_theta_T] on an ordered buffer: the average over all m^T index sequences."""
    buffer = np.asarray(buffer)
    k = algo.bandit.n_arms
    seqs = np.array(list(itertools.product(range(algo.m), repeat=algo.steps)))
    drawn = buffer[seqs]
    arm = np.where(drawn % 2 == 1, drawn // 2, -1)
    counts = np.bincount(buffer // 2, minlength=k)
    theta = np.tile(np.log(algo.behavior), (len(seqs), 1))
    for step, alpha in enumerate(algo.step_sizes):
        theta = pg_step(theta, arm[:, step], alpha, counts, algo.behavior, algo.m, algo.M)
    return softmax(theta, axis=1).mean(0)


def traj_probs(bandit, pi):
    return np.stack([pi * (1 - bandit.arm_means), pi * bandit.arm_means], -1).ravel()


# ---------------------------------------------------------------- the algorithm itself


def test_pg_step_is_appendix_a7_update():
    """Untruncated: theta + alpha grad p^theta(a, r) / p^pi_hat(a, r) R, by jax.grad."""
    mu = np.array([0.3, 0.6, 0.9])
    behavior = np.array([0.5, 0.2, 0.3])
    theta = np.array([[0.4, -0.3, 0.1]])
    for a in range(3):
        for r in (0, 1):
            p_hat = behavior[a] * (mu[a] if r else 1 - mu[a])
            prob = lambda th, a=a, r=r: jax.nn.softmax(th)[a] * (mu[a] if r else 1 - mu[a])  # noqa: E731
            expected = (
                theta[0] + 0.7 * np.asarray(jax.grad(prob)(jnp.asarray(theta[0]))) / p_hat * r
            )
            got = pg_step(theta, np.array([a if r else -1]), 0.7, np.ones(3), behavior, 3, INF)
            np.testing.assert_allclose(got[0], expected, rtol=1e-6, atol=1e-12)


def test_truncation_keeps_the_constraint_and_only_shortens():
    rng = np.random.default_rng(3)
    bandit = Bandit(np.array([0.2, 0.5, 0.8]))
    behavior = np.array([0.2, 0.3, 0.5])
    buffers = rng.choice(6, size=(500, 4), p=bandit.outcome_probs(behavior))
    counts = np.stack([np.sum(buffers // 2 == a, 1) for a in range(3)], 1)
    theta = np.tile(np.log(behavior), (500, 1))
    for _ in range(6):
        arm = np.where(buffers[:, 0] % 2 == 1, buffers[:, 0] // 2, -1)
        free = pg_step(theta, arm, 2.0, counts, behavior, 4, INF)
        new = pg_step(theta, arm, 2.0, counts, behavior, 4, 0.3)
        lam = np.linalg.norm(new - theta, axis=1) / np.maximum(
            np.linalg.norm(free - theta, axis=1), 1e-300
        )
        assert (lam <= 1 + 1e-12).all()
        np.testing.assert_allclose(  # along the step's own direction
            new - theta, lam[:, None] * (free - theta), atol=1e-12
        )
        assert (biris_constraint(softmax(new, axis=1), counts, behavior, 4) <= 0.3).all()
        theta = new
    assert (lam < 0.999).any()  # the constraint was active somewhere


def test_exact_average_equals_all_index_sequences():
    """Grouping buffers, merging sequences and summing over outcomes change nothing."""
    bandit = Bandit(np.array([0.2, 0.5, 0.8]))
    behavior = np.array([0.5, 0.3, 0.2])
    for alphas, M in [((1.0, 0.7, 0.5), 0.3), ((1.5,) * 3, 0.3), ((1.5,) * 3, INF)]:
        algo = OffPolicySPG(bandit, behavior, 3, np.array(alphas), M)
        for buffer in [(1, 3, 5), (1, 1, 2), (0, 5, 3), (5, 5, 5), (0, 2, 4)]:
            counts = np.bincount(buffer, minlength=6)[None]
            np.testing.assert_allclose(
                algo.mean_policies(counts)[0], brute_mean_policy(algo, buffer), atol=1e-13
            )


# ---------------------------------------------------------------- Definition 2, Theorem 5


def test_buffer_ignoring_algorithm_has_beta_zero():
    """SPG run on a fixed buffer, whatever B it is given: beta_emp is 0 (and so is the bias)."""
    bandit = Bandit(np.array([0.2, 0.5, 0.8]))
    behavior = np.full(3, 1 / 3)
    algo = OffPolicySPG(bandit, behavior, 4, np.array([1.0] * 4), INF)
    fixed = algo.mean_policies(np.array([[0, 1, 0, 1, 0, 2]]))  # the buffer it always uses
    assert not np.allclose(fixed, behavior)  # it does learn something
    beta, j_hat, j = measure(bandit, behavior, 4, lambda c: np.repeat(fixed, len(c), 0))
    assert beta == 0.0
    assert abs(j_hat - j) < 1e-12  # IS is unbiased for a policy that ignores B
    beta_own, j_hat_own, j_own = measure(bandit, behavior, 4, algo.mean_policies)
    assert beta_own > 0.1 and j_hat_own - j_own > 0.05  # the same SPG on its own buffer


@pytest.mark.parametrize(
    "means, behavior, alphas, M, stated_holds",
    [
        ((0.3, 0.9), (0.6, 0.4), (2.0, 1.0, 0.5), 0.5, True),
        # `biris theory stability --m 3 --steps 3`, M = inf: the stated Theorem 5 fails
        ((0.2, 0.5, 0.8), (1 / 3, 1 / 3, 1 / 3), (1.0, 1.0, 1.0), INF, False),
    ],
)
def test_beta_and_bias_against_ordered_buffers_and_the_proof_identity(
    means, behavior, alphas, M, stated_holds
):
    """Brute force over every ordered buffer of Gamma^m (m = 3): beta_emp by replacing one
    entry, the reuse bias directly, and Appendix A.6's identity E[reuse error] =
    (1/m) sum_i E_{B, tau}[(p^{O(B)} - p^{O(B^(i<-tau))})(tau_i) R(tau_i) / p_hat(tau_i)].
    """
    bandit = Bandit(np.array(means))
    behavior = np.array(behavior)
    m, n_out = 3, 2 * len(means)
    algo = OffPolicySPG(bandit, behavior, m, np.array(alphas), M)
    p_hat = bandit.outcome_probs(behavior)
    buffers = list(itertools.product(range(n_out), repeat=m))
    mean = {b: traj_probs(bandit, brute_mean_policy(algo, b)) for b in buffers}
    prob = {b: math.prod(p_hat[list(b)]) for b in buffers}
    reward = np.arange(n_out) % 2  # R(a, r) = r
    swap = lambda b, i, t: b[:i] + (t,) + b[i + 1 :]  # noqa: E731

    beta = max(
        np.max(mean[b] - mean[swap(b, i, t)])
        for b in buffers
        for i in range(m)
        for t in range(n_out)
    )
    bias = sum(
        prob[b] * (np.mean([mean[b][o] / p_hat[o] * reward[o] for o in b]) - mean[b] @ reward)
        for b in buffers
    )
    proof_term = sum(
        prob[b]
        * p_hat[t]
        * (mean[b][b[i]] - mean[swap(b, i, t)][b[i]])
        * reward[b[i]]
        / p_hat[b[i]]
        / m
        for b in buffers
        for i in range(m)
        for t in range(n_out)
    )
    r = stability(
        m=m, arm_means=means, behavior=behavior, step_sizes=alphas, steps=3, M_values=(M,)
    )
    assert r.rows[0].beta_emp == pytest.approx(beta, abs=1e-13)
    assert r.rows[0].reuse_bias == pytest.approx(bias, abs=1e-13)
    assert bias == pytest.approx(proof_term, abs=1e-13)
    assert bias > 0.01
    assert (abs(bias) <= beta) == stated_holds
    assert r.theorem5_as_stated() == [stated_holds]
    assert abs(bias) <= len(means) * beta  # the bound the proof supports


@pytest.mark.parametrize("k, mu", [(2, 0.5), (3, 0.5), (4, 0.5), (4, 0.8)])
def test_one_step_closed_form_and_the_stated_theorem5_can_fail(k, mu):
    """m = 1, T = 1, equal arms, uniform behaviour. A rewarded draw of arm a moves pi(a)
    up by D = 1 / (1 + (K - 1) e^-alpha) - 1/K; so the reuse bias is mu K D and
    beta_emp = D K / (K - 1) max(mu, 1 - mu): their ratio is (K - 1) mu / max(mu, 1 - mu).
    For K >= 3 that exceeds 1 (the stated |RB| <= beta fails) but never K (as proved)."""
    alpha = 1.0
    d = 1 / (1 + (k - 1) * math.exp(-alpha)) - 1 / k
    r = stability(m=1, arm_means=(mu,) * k, step_sizes=(alpha,), steps=1, M_values=(INF,))
    row = r.rows[0]
    assert row.reuse_bias == pytest.approx(mu * k * d, rel=1e-12)
    assert row.beta_emp == pytest.approx(d * k / (k - 1) * max(mu, 1 - mu), rel=1e-12)
    assert r.theorem5_as_stated() == [k - 1 <= max(mu, 1 - mu) / mu]
    assert r.theorem5_as_proved() == [True]


def test_theorem5_and_6_on_the_shipped_setting(shipped):
    r = shipped
    assert all(r.theorem5_as_stated())  # |RB| <= beta_emp, as the paper states it
    assert all(r.theorem5_as_proved())
    assert all(r.theorem6_holds())
    assert r.falls_with_M()
    rows = sorted(r.rows, key=lambda row: row.M)
    assert rows[0].M == 0 and rows[0].beta_emp == 0 and abs(rows[0].reuse_bias) < 1e-12
    assert rows[-1].M == INF and rows[-1].reuse_bias > 0.2 and rows[-1].beta_emp > 0.3
    for row in rows:
        assert row.max_l <= row.M + 1e-12
        assert abs(row.reuse_bias) <= row.beta_emp + 1e-12  # Theorem 5, per M (float slack)
        bound = theorem6_bound(r.step_sizes, min(row.M, row.max_l), r.l1, r.l2)
        assert row.theorem6 == pytest.approx(bound) and row.beta_emp <= bound


@pytest.mark.parametrize("seed", range(6))
def test_proved_bounds_hold_on_random_settings(seed):
    rng = np.random.default_rng(seed)
    k = int(rng.integers(2, 5))
    m = int(rng.integers(1, 4))
    behavior = rng.dirichlet(np.full(k, 2.0))
    steps = int(rng.integers(1, 4))
    r = stability(
        m=m,
        arm_means=rng.uniform(0, 1, k),
        behavior=behavior / behavior.sum(),
        step_sizes=rng.uniform(0.2, 5.0, steps),
        steps=steps,
        M_values=(0.0, float(rng.uniform(0.05, 1.0)), INF),
    )
    assert all(r.theorem5_as_proved()) and all(r.theorem6_holds())
    assert r.rows[0].beta_emp == 0 and abs(r.rows[0].reuse_bias) < 1e-12
    assert all(row.max_l <= row.M + 1e-12 for row in r.rows)  # softmax(log pi_hat) rounding


def test_theorem6_constants_are_suprema():
    bandit = Bandit(np.array([0.1, 0.5, 0.7]))
    l1, l2 = theorem6_constants(bandit)
    rng = np.random.default_rng(0)
    thetas = rng.normal(0, 3, (2000, 3))
    pi = softmax(thetas, axis=1)
    grad_log = np.linalg.norm(np.eye(3)[None] - pi[:, None, :], axis=2)  # |e_a - pi|
    assert grad_log.max() <= l1
    jac = np.asarray(jax.vmap(jax.jacobian(jax.nn.softmax))(jnp.asarray(thetas)))  # d pi_a/d th
    p_r = np.stack([bandit.arm_means, 1 - bandit.arm_means], 1)  # P(r | a)
    grad_p = np.linalg.norm(jac, axis=2)[:, :, None] * p_r[None]  # |grad p^theta(a, r)|
    assert grad_p.max() <= l2 + 1e-9
    # approached: pi = (1/2, 1/2 - e, e) and tau = (arm 0, r = 0), P(r | a) = 0.9
    th = jnp.log(jnp.array([0.5, 0.5 - 1e-6, 1e-6]))
    g = jax.grad(lambda t: jax.nn.softmax(t)[0] * 0.9)(th)
    assert float(jnp.linalg.norm(g)) == pytest.approx(l2, rel=1e-5)
    near = np.linalg.norm(np.eye(3)[0] - softmax(np.array([0.0, 30.0, 0.0])))
    assert near == pytest.approx(l1, rel=1e-9)


# ---------------------------------------------------------------- enumeration vs sampling


@pytest.mark.parametrize("M", [0.3, INF])
def test_enumeration_agrees_with_sampling(M):
    bandit = Bandit(np.array([0.2, 0.5, 0.8]))
    behavior = np.array([0.5, 0.3, 0.2])
    algo = OffPolicySPG(bandit, behavior, 3, np.array([1.0, 0.7, 0.5, 0.4]), M)
    _, j_hat, j = measure(bandit, behavior, 3, algo.mean_policies)
    mean, se = simulate_reuse_error(algo, 50_000, np.random.default_rng(7))
    assert abs(mean - (j_hat - j)) < 4 * se and se < 0.03 * (j_hat - j)
    buffer = [1, 0, 5]  # (arm 0, r 1), (arm 0, r 0), (arm 2, r 1)
    exact = algo.mean_policies(np.bincount(buffer, minlength=6)[None])[0]
    runs = algo.sample_policies(buffer, 20_000, np.random.default_rng(8))
    assert np.all(np.abs(runs.mean(0) - exact) < 4 * runs.std(0) / math.sqrt(len(runs)))
    assert not np.allclose(exact, behavior, atol=0.02)


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"step_sizes": (0.0,)}, r"step size must be in \(0, inf\), got 0"),
        ({"step_sizes": (1.0, -0.5), "steps": 2}, r"step size must be in \(0, inf\), got -0.5"),
        ({"step_sizes": (1.0, 1.0), "steps": 3}, "step_sizes must list 1 or steps = 3"),
        ({"steps": 0}, "steps must be an integer >= 1, got 0"),
        ({"M_values": (0.1, -0.2)}, r"M must be in \[0, inf\], got -0.2 \(L\(pi, B\) >= 0"),
        ({"M_values": (math.nan,)}, r"M must be in \[0, inf\], got nan"),
        ({"M_values": ()}, "M_values must list at least one"),
        ({"m": 0}, "m must be an integer >= 1"),
        ({"steps": 12}, "draw sequences is more than"),
        ({"behavior": (0.5, 0.5, 0.0)}, "behavior must give every arm a positive"),
    ],
)
def test_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        stability(**kwargs)


# ---------------------------------------------------------------- command line


def test_cli_prints_table_and_writes_png(tmp_path, capsys):
    plot = tmp_path / "new" / "folder" / "s.png"
    argv = ["theory", "stability", "--m", "3", "--steps", "3", "--M", "0", "0.2", "inf"]
    assert main([*argv, "--plot", str(plot)]) == 0
    out = capsys.readouterr().out
    assert "| M " in out and "beta_emp" in out and "Thm 6 bound" in out
    table = [line for line in out.splitlines() if line.startswith("| ") and "---" not in line]
    assert len(table) == 4  # header + one row per M
    stated = [line.split("|")[7].strip() for line in table[1:]]
    verdict = "holds for every M" if stated == ["yes"] * 3 else "VIOLATED"
    assert f"Theorem 5 as stated, |reuse bias| <= beta_emp: {verdict}" in out
    assert "= 3 beta_emp: holds for every M" in out
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_default_plot_path_is_out_folder():
    assert StabilityCommand().plot == Path("out/stability.png")


def test_cli_help(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["theory", "stability", "--help"])
    assert exc.value.code == 0
    assert "--step-sizes" in capsys.readouterr().out


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--step-sizes", "0"], "step size must be in (0, inf), got 0"),
        (["--step-sizes", "-1"], "step size must be in (0, inf), got -1"),
        (["--steps", "0"], "steps must be an integer >= 1, got 0"),
        (["--M", "0.5", "-1"], "M must be in [0, inf], got -1 (L(pi, B) >= 0 for every policy"),
        (["--plot", "stability.txt"], "plot must be a path ending in .png"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(extra, match, tmp_path, capsys):
    plot = [] if "--plot" in extra else ["--plot", str(tmp_path / "out" / "s.png")]
    assert main(["theory", "stability", "--m", "2", "--steps", "2", *plot, *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("biris: error:") and match in err and "\n" not in err
    assert not (tmp_path / "out").exists()  # nothing written before the error
