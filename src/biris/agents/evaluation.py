"""A trainer's evaluations: per seed, ``eval_episodes`` deterministic test episodes and
the actor-critic reuse error of Sec. 4.3.

``reuse_error`` is the mean ``Q(s, pi(s))`` over buffer states minus the discounted
Monte-Carlo return of the test episodes; ``reuse_error_init`` the same with ``Q`` at the
test episodes' initial states. All seeds' test episodes step together, their actions from
one vmapped call.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from biris.agents.common import Agent, jit
from biris.agents.config import ExperimentConfig
from biris.diagnostics import (
    evenly_spaced,
    reuse_error_ci,
    reuse_error_parts,
    warn_if_signs_differ,
)
from biris.rollouts import rollout


class Evaluator:
    """The evaluations of a trainer's seeds (``Trainer.evaluate``).

    ``greedy`` and ``q_of_greedy`` are the trainer's compiled, seed-vmapped programs: the
    test-time actions, and the mean ``Q(s, pi(s))`` over states. The test envs
    (``make_env()``, ``eval_episodes`` per seed) are made at the first evaluation and kept.
    With ``ci``, each evaluation also gives the bootstrap CI of ``reuse_error``
    (``ci_low``, ``ci_high``)."""

    def __init__(
        self,
        cfg: ExperimentConfig,
        seeds: Sequence[int],
        agent: Agent,
        make_env: Callable,
        to_env: Callable,
        greedy: Callable,
        q_of_greedy: Callable,
        *,
        ci: bool = False,
    ):
        self.cfg, self.seeds, self.agent = cfg, list(seeds), agent
        self.make_env, self.to_env = make_env, to_env
        self.greedy, self.q_of_greedy, self.ci = greedy, q_of_greedy, ci
        self.envs = None  # the test envs, seed by seed
        self._q_states = None  # Q(s, pi(s)) at each state, made for the first CI
        self._sign_warned: set[int] = set()

    def __call__(self, state, buffers, stopped, index: int, step: int) -> dict[str, np.ndarray]:
        """Deterministic test episodes and the reuse error (Sec. 4.3), one value per seed.

        Args:
          state: the seeds' learner state (stacked on axis 0).
          buffers: each seed's replay buffer.
          stopped: whether each seed has stopped (NaN for it: it has no evaluation).
          index: which evaluation of the run this is (seeds its test episodes).
          step: the current step (named in a warning).

        Returns:
          ``{field: one value per seed}`` for each of ``EVAL_FIELDS``, and with ``ci`` the
          CI of ``reuse_error``.
        """
        c = self.cfg
        n, e = c.seeds, c.eval_episodes
        if self.envs is None:
            self.envs = [[self.make_env() for _ in range(e)] for _ in range(n)]
        envs = [env for row in self.envs for env in row]
        seeds = [
            int(np.random.SeedSequence([s, 2, index, j]).generate_state(1)[0])
            for s in self.seeds
            for j in range(e)
        ]

        def greedy(obs):  # all seeds' test episodes, (n * e, obs_dim), in one vmapped call
            actions = self.greedy(state, jnp.asarray(obs.reshape(n, e, -1)))
            return np.asarray(actions).reshape(n * e, -1)

        active = ~stopped.repeat(e)  # a stopped seed has no evaluation
        runs = rollout(greedy, envs, gamma=c.gamma, seeds=seeds, to_env=self.to_env, active=active)
        ret = runs.returns.reshape(n, e)
        init_obs = runs.initial_obs.reshape(n, e, -1)
        idx = evenly_spaced(len(buffers[0]), c.reuse_states)
        buffer_obs = np.stack([buf.obs[idx] for buf in buffers])
        q_buffer = np.asarray(self.q_of_greedy(state, jnp.asarray(buffer_obs)))
        q_init = np.asarray(self.q_of_greedy(state, jnp.asarray(init_obs)))
        out = {
            "return_mean": ret.mean(axis=1),
            "return_std": ret.std(axis=1),
            **reuse_error_parts(q_buffer, q_init, runs.discounted_returns.reshape(n, e)),
        }
        if self.ci:  # the CI of reuse_error, for its reuse/ci_* scalars
            discounted = runs.discounted_returns.reshape(n, e)
            out.update(self.reuse_ci(state, buffer_obs, discounted, stopped))
        if stopped.any():
            out = {k: np.where(stopped, np.nan, v) for k, v in out.items()}
        self.warn_on_sign(out, step)
        return out

    def reuse_ci(self, state, buffer_obs, discounted_returns, stopped) -> dict[str, np.ndarray]:
        """Per seed, the bootstrap CI of ``reuse_error`` (``diagnostics.reuse_error_ci``:
        buffer states and test episodes resampled).

        Args:
          state: the seeds' learner state.
          buffer_obs: each seed's buffer states, ``(n_seeds, n_states, obs_dim)``.
          discounted_returns: each seed's test episodes' discounted returns.
          stopped: whether each seed has stopped.

        Returns:
          ``{"ci_low", "ci_high"}``, one value per seed; NaN for a stopped seed and with
          fewer than 2 test episodes.
        """
        if self._q_states is None:
            agent = self.agent
            self._q_states = jit(jax.vmap(lambda st, o: agent.q_value(st, o, agent.greedy(st, o))))
        q = np.asarray(self._q_states(state, jnp.asarray(buffer_obs)), np.float64)
        ci = np.full((len(self.seeds), 2), np.nan)
        for i, s in enumerate(self.seeds):
            if discounted_returns.shape[1] >= 2 and not stopped[i]:
                ci[i] = reuse_error_ci(q[i], discounted_returns[i], seed=s)
        return {"ci_low": ci[:, 0], "ci_high": ci[:, 1]}

    def warn_on_sign(self, ev: dict, step: int) -> None:
        """``ReuseErrorSignWarning`` the first time a seed's two reuse errors disagree in sign.

        Args:
          ev: an evaluation (``reuse_error`` and ``reuse_error_init``, one value per seed).
          step: its step, named in the warning.
        """
        for i, s in enumerate(self.seeds):
            if s not in self._sign_warned and warn_if_signs_differ(
                float(ev["reuse_error"][i]),
                float(ev["reuse_error_init"][i]),
                f"seed {s}, step {step}",
            ):
                self._sign_warned.add(s)
