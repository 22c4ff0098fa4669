"""``biris theory ...``: each theorem as a typed command that prints a small table."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from biris._checks import check_fits, check_int
from biris._format import markdown_table
from biris.cli._preflight import OutputPath, preflight
from biris.errors import InputError
from biris.theory.bounds import finite_class_bound, theorem4_bound
from biris.theory.stability import DEFAULT_M_VALUES, plot_stability, stability

# bandit and construction (scipy, JAX) are imported where they run: parsing needs neither


@dataclass
class Theorem1Command:
    """Theorem 1: the buffer-optimal policy of a finite class is overestimated (exact, bandit)."""

    m: int = 5
    """Buffer size (trajectories per buffer); every buffer of this size is enumerated."""
    arm_means: tuple[float, ...] = (0.2, 0.5, 0.8)
    """Bernoulli reward mean of each arm, each in [0, 1]."""
    resolution: int = 4
    """H = every policy whose probabilities are multiples of 1/resolution."""

    def run(self) -> str:
        from biris.theory.bandit import theorem1

        r = theorem1(m=self.m, arm_means=self.arm_means, resolution=self.resolution)
        head = (
            f"Theorem 1 on a {len(self.arm_means)}-armed Bernoulli bandit, uniform behaviour, "
            f"m = {self.m}, O*(B) = argmax over H of J_hat_B (IS). Exact over all buffers."
        )
        verdict = "holds" if r.reuse_bias >= 0 else "VIOLATED"
        return f"{head}\n\n{markdown_table(r.rows())}\n\nE[J_hat(O*)] >= E[J(O*)]: {verdict}"


@dataclass
class Theorem2Command:
    """Theorem 2: one off-policy PG step already makes J_hat optimistic (exact, softmax bandit)."""

    m: int = 4
    """Buffer size; every buffer of this size is enumerated."""
    arm_means: tuple[float, ...] = (0.2, 0.5, 0.8)
    """Bernoulli reward mean of each arm, each in [0, 1]."""
    step_sizes: tuple[float, ...] = (0.0, 1e-3, 1e-2, 1e-1, 1.0)
    """Learning rates eta of theta' = theta + eta grad J_hat_B (each >= 0)."""

    def run(self) -> str:
        from biris.theory.bandit import theorem2

        rows, n_buffers = theorem2(m=self.m, arm_means=self.arm_means, step_sizes=self.step_sizes)
        table = [
            {
                "step size": r.step_size,
                "E[J_hat(theta')]": r.expected_j_hat,
                "E[J(theta')]": r.expected_j,
                "reuse bias": r.reuse_bias,
                "first-order term": r.first_order,
            }
            for r in rows
        ]
        head = (
            f"Theorem 2: one PG step from the uniform softmax policy (= behaviour), "
            f"m = {self.m}, exact over {n_buffers} buffers. First-order term = "
            "eta * tr Cov_B(grad J_hat), the proof's leading term."
        )
        return f"{head}\n\n{markdown_table(table, digits=6)}"


@dataclass
class Theorem3Command:
    """Theorem 3: an environment where E[J(O*)] <= eps while E[J_hat(O*)] >= M."""

    n: int = 5
    """Replay buffer size n (>= 1)."""
    M: float = 10.0
    """Target for the estimated return E[J_hat(O*)] (>= 1)."""
    eps: float = 0.1
    """Target for the true return E[J(O*)], in (0, 1)."""
    buffers: int = 20_000
    """Buffers sampled to simulate O*."""
    seed: int = 0
    """Seed of the buffer sampling."""

    def run(self) -> str:
        from biris.theory.construction import simulate_theorem3, theorem3_environment

        env = theorem3_environment(self.n, self.M, self.eps)
        # the simulation holds (buffers, n) arrays and an (n, n) comparison per buffer
        buffers = check_int("buffers", self.buffers, minimum=2)
        check_fits("buffers", buffers, 48 * env.n + 9 * env.n**2, f"buffers of n = {env.n}")
        sim = simulate_theorem3(env, n_buffers=self.buffers, seed=self.seed)
        rows = [
            {
                "quantity": "E[J(O*)]",
                "closed form": env.expected_j(),
                "paper's form": env.expected_j(),
                "simulated": sim.mean_j,
                "sim. s.e.": sim.se_j,
                "target": f"<= {self.eps:g}",
            },
            {
                "quantity": "E[J_hat(O*)]",
                "closed form": env.expected_j_hat(),
                "paper's form": env.expected_j_hat_paper(),
                "simulated": sim.mean_j_hat,
                "sim. s.e.": sim.se_j_hat,
                "target": f">= {self.M:g}",
            },
        ]
        head = (
            f"Theorem 3 construction: a = {env.a}, b = {env.b}, x = {env.x}, "
            f"M1 = {env.m1} rewarding and M2 = {env.m2} unrewarding actions, buffer n = {env.n}, "
            f"{sim.n_buffers} simulated buffers (seed {self.seed})."
        )
        note = (
            "The paper's form of E[J_hat] assumes the rewarded entries of a buffer are distinct "
            "actions; the closed form counts repeats exactly (O* then scores higher)."
        )
        ok = env.expected_j() <= self.eps and env.expected_j_hat() >= self.M
        return (
            f"{head}\n\n{markdown_table(rows)}\n\n{note}\n"
            f"E[J] <= eps and E[J_hat] >= M: {'holds' if ok else 'VIOLATED'}"
        )


@dataclass
class ExampleCommand:
    """Appendix E: |reuse error| = 1 for every buffer size (J = 1, J_hat = 0)."""

    buffer_sizes: tuple[int, ...] = (1, 10, 100, 1000, 10000)
    """Buffer sizes m to try (each >= 1)."""
    seed: int = 0
    """Seed of the buffer sampling."""

    def run(self) -> str:
        from biris.theory.construction import appendix_e_example

        for m in self.buffer_sizes:  # a buffer: its actions, their set and their densities
            check_fits("buffer size", check_int("buffer size", m, minimum=1), 200, "its buffer")
        rows = appendix_e_example(self.buffer_sizes, seed=self.seed)
        table = [
            {"m": r.m, "J(O(B))": r.j, "J_hat(O(B))": r.j_hat, "reuse error": r.reuse_error}
            for r in rows
        ]
        head = (
            "Appendix E: reward 1 for every action, pi_hat = N(0, 1), O(B) zeroes the density "
            "at the buffer's actions. J by numerical integration, J_hat by IS."
        )
        return f"{head}\n\n{markdown_table(table)}"


@dataclass
class StabilityCommand:
    """Definition 2, Theorems 5-6: stability and reuse bias of off-policy SPG with L(pi, B) <= M."""

    m: int = 5
    """Buffer size; every buffer of this size is enumerated."""
    arm_means: tuple[float, ...] = (0.2, 0.5, 0.8)
    """Bernoulli reward mean of each arm, each in [0, 1]; the behaviour policy is uniform."""
    steps: int = 8
    """T, the number of SPG steps (>= 1); every sequence of the T draws is enumerated."""
    step_sizes: tuple[float, ...] = (1.0,)
    """Step sizes alpha_k, each > 0: one value for every step, or T values alpha_0..alpha_T-1."""
    M: tuple[float, ...] = DEFAULT_M_VALUES
    """Bounds M >= 0 on L(pi_theta_k, B), kept by step truncation; inf = unconstrained."""
    plot: Path = Path("out/stability.png")
    """PNG written with reuse bias and beta_emp against M (its folder is created)."""

    def outputs(self) -> list[OutputPath]:
        return [OutputPath("--plot", self.plot, "png")]

    def run(self) -> str:
        preflight(self.outputs())
        plot = self.plot
        r = stability(
            m=self.m,
            arm_means=self.arm_means,
            step_sizes=self.step_sizes,
            steps=self.steps,
            M_values=self.M,
        )
        stated, proved, thm6 = r.theorem5_as_stated(), r.theorem5_as_proved(), r.theorem6_holds()
        table = [
            {
                "M": f"{row.M:g}",
                "max L reached": row.max_l,
                "beta_emp": row.beta_emp,
                "E[J_hat]": row.expected_j_hat,
                "E[J]": row.expected_j,
                "reuse bias": row.reuse_bias,
                "Thm 5 as stated": ok,
                f"{r.reward_mass:g} beta_emp": r.reward_mass * row.beta_emp,
                "Thm 6 bound": row.theorem6,
            }
            for row, ok in zip(r.rows, stated)
        ]
        plot_stability(r, plot)
        k, t = r.bandit.n_arms, r.step_sizes.size
        alphas = r.step_sizes
        alpha_text = f"{alphas[0]:g}" if (alphas == alphas[0]).all() else "given per step"
        means = ", ".join(f"{a:g}" for a in r.bandit.arm_means)
        head = (
            f"Off-policy SPG (Appendix A.7) on a {k}-armed Bernoulli bandit (means {means}), "
            "uniform behaviour = initial softmax policy,\n"
            f"m = {r.m}, T = {t}, alpha_k = {alpha_text} (sum {alphas.sum():g}); "
            "L(pi, B) <= M kept by truncating each step along its direction.\n"
            f"Exact over {r.n_buffers} buffers and, for each, all {r.m}^{t} draw sequences "
            f"(summed as {k + 1}^{t} = {r.n_sequences} outcome sequences).\n"
            f"L1 = {r.l1:.4f}, L2 = {r.l2:.4f}; Thm 6 bound = (sum alpha)(2 + 2M) L1 L2 with "
            "M = min(M, max L reached); Thm 5 as stated: |reuse bias| <= beta_emp."
        )

        def verdict(oks: list[bool]) -> str:
            bad = [f"{row.M:g}" for row, ok in zip(r.rows, oks) if not ok]
            return f"VIOLATED at M = {', '.join(bad)}" if bad else "holds for every M"

        lines = [
            f"Theorem 5 as stated, |reuse bias| <= beta_emp: {verdict(stated)}",
            f"Theorem 5 as its proof gives it, |reuse bias| <= sum_tau R(tau) beta_emp = "
            f"{r.reward_mass:g} beta_emp: {verdict(proved)}",
            f"Theorem 6, beta_emp <= (sum alpha)(2 + 2M) L1 L2: {verdict(thm6)}",
            "beta_emp and |reuse bias| never grow as M falls: "
            + ("yes" if r.falls_with_M() else "no"),
            f"plot: {plot}",
        ]
        return f"{head}\n\n{markdown_table(table)}\n\n" + "\n".join(lines)


TheoryCommand = (
    Annotated[Theorem1Command, tyro.conf.subcommand("theorem1")]
    | Annotated[Theorem2Command, tyro.conf.subcommand("theorem2")]
    | Annotated[Theorem3Command, tyro.conf.subcommand("theorem3")]
    | Annotated[ExampleCommand, tyro.conf.subcommand("example")]
    | Annotated[StabilityCommand, tyro.conf.subcommand("stability")]
)


@dataclass
class Theory:
    """Executable theorems of the paper, each printed as a small table."""

    which: tyro.conf.OmitArgPrefixes[TheoryCommand]

    def run(self) -> str:
        return self.which.run()


@dataclass
class Bound:
    """High-probability bounds on |reuse error|: Theorem 4 and (given |H|) Appendix C."""

    m: int
    """Buffer size (trajectories, >= 2)."""
    eps1: float
    """Trajectory KL[p^pi || p^pi_hat] of the trained policy (>= 0)."""
    eps2: float
    """Buffer term mean_i |1 - p^pi(tau_i)/p^pi_hat(tau_i)| (>= 0)."""
    delta: float = 0.05
    """Failure probability, in (0, 1)."""
    max_ratio: float | None = None
    """Appendix C: max over H and trajectories of p^pi/p^pi_hat (needs --n-hypotheses)."""
    n_hypotheses: int | None = None
    """Appendix C: size of the finite hypothesis class H."""

    def run(self) -> str:
        rows = [
            {
                "bound": "Theorem 4",
                "value": theorem4_bound(self.m, self.eps1, self.eps2, self.delta),
            }
        ]
        if (self.max_ratio is None) != (self.n_hypotheses is None):
            raise InputError("give both --max-ratio and --n-hypotheses for the Appendix C bound")
        if self.max_ratio is not None:
            value = finite_class_bound(self.m, self.max_ratio, self.n_hypotheses, self.delta)
            rows.append({"bound": "Appendix C (finite H)", "value": value})
        head = f"With probability >= {1 - self.delta:g} over buffers of m = {self.m} trajectories:"
        return f"{head}\n\n{markdown_table(rows)}"
