"""The training loop: N seeds stepped together, one vmapped compiled update for all.

Per environment step (after the random warm-up), one compiled call does the gradient
update *and* picks the next behaviour action with the updated actor, so the host loop is
``env.step -> buffer.add -> buffer.sample -> step_fn -> update_priorities``
(``biris.agents.stepping``). Each seed owns its environment, buffer (with its own
``np.random.Generator``), warm-up generator and JAX key, so a seed trained alone or in a
batch follows the same course (the update is always vmapped, also for one seed); the
numbers agree to float rounding, not bit for bit, since XLA may order a reduction
differently for another batch size.

Every ``eval_every`` steps: ``eval_episodes`` deterministic test episodes per seed, and
the actor-critic reuse error of Sec. 4.3 (``biris.agents.evaluation``): mean
``Q(s, pi(s))`` over buffer states minus the discounted Monte-Carlo return of the test
episodes (``reuse_error``), and the same with ``Q`` at the test episodes' initial states
(``reuse_error_init``). A seed whose loss becomes NaN or infinite stops there
(``biris.agents.divergence``).

Checkpoints hold parameters, optimiser states, buffers, every RNG, the environments'
exact MuJoCo state, the curves and the wall time so far, as arrays and JSON in one
``checkpoint.npz`` (``biris.agents.checkpoint``: nothing in it can run code when read);
resuming continues bit for bit.

A ``Trainer``'s options:

- ``checkpoint_dir``: where ``checkpoint.npz`` is written (every ``checkpoint_every``
  steps, else at each evaluation), a local folder or a pyarrow/fsspec URI such as
  ``s3://bucket/ckpt/run1``; ``Trainer.resume(dir)`` continues from it.
- ``progress=True``: the progress on stderr (steps, steps/s, ETA, last evaluation): a bar
  on a terminal, one line per evaluation elsewhere.
- ``tensorboard_dir``: TensorBoard scalars there (one run folder per seed, needs
  ``tensorboardX``): the evaluation fields and steps/s at each evaluation, and every
  ``log_every`` steps the last update's losses and BIRIS penalty and the mean return of
  the training episodes finished since.
- ``env_fn``: a factory of one's own (``() -> gymnasium.Env``) instead of the registered
  task ``cfg.env``, which then only names the run; left at its default, the run is named
  after its env (``env.spec.id``, else the env's class). ``wrappers``: callables ``env ->
  env`` applied in order to every training and test env (e.g. gymnasium's wrappers). The
  env needs a 1-D Box observation space and a bounded 1-D Box action space.

Resuming is exact for MuJoCo tasks (their simulator state is in the checkpoint). For any
other task the checkpoint holds the learner, the buffers, every RNG and the curves
exactly, and each seed's current training episode starts afresh (a reset drawn from the
seed and the step); pass the same ``env_fn`` and ``wrappers`` to ``resume``.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import time
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from biris._checks import check_int
from biris._progress import RunProgress, steps_per_s
from biris._provenance import git_revision
from biris.agents.checkpoint import (
    CheckpointDir,
    is_uri,
    load_trainer_state,
    trainer_config,
    trainer_state,
)
from biris.agents.common import fast_compile, jit
from biris.agents.config import ExperimentConfig, check_config
from biris.agents.divergence import stop_non_finite
from biris.agents.env_source import DEFAULT_ENV, PolicyEnv, env_label, factory_path
from biris.agents.envs import TaskSpec, build_env, env_spec
from biris.agents.evaluation import Evaluator
from biris.agents.factory import make_agent
from biris.agents.logging import RunReports, TensorBoardScalars
from biris.agents.policy import Policy
from biris.agents.result import EVAL_FIELDS, RunResult
from biris.agents.stepping import (
    make_buffer,
    sample_batch,
    step_envs,
    update_priorities,
    warmup_actions,
)
from biris.diagnostics import mean_q
from biris.errors import InputError

_clock = time.perf_counter  # the clock of wall_s; tests replace it


@functools.cache
def _programs(agent_cfg: ExperimentConfig, obs_dim: int, act_dim: int, fast: bool):
    """The agent and its compiled, seed-vmapped functions (shared by runs of one agent)."""
    agent = make_agent(agent_cfg, obs_dim, act_dim)

    def act(state, obs, key):
        key, k = jax.random.split(key)
        action, logp = agent.explore(state, obs, k)
        return action, logp, key

    def fused(state, batch, next_obs, key, actor_step):
        key, k_update, k_act = jax.random.split(key, 3)
        state, metrics = agent.update(state, batch, k_update, actor_step)
        action, logp = agent.explore(state, next_obs, k_act)
        return state, key, action, logp, metrics

    def q_of_greedy(state, obs):
        return mean_q(
            functools.partial(agent.greedy, state), functools.partial(agent.q_value, state), obs
        )

    steps = {
        flag: jit(jax.vmap(lambda s, b, o, k, f=flag: fused(s, b, o, k, f)), donate_argnums=(0,))
        for flag in (False, True)
    }
    return (
        agent,
        jit(jax.vmap(act)),
        steps,
        jit(jax.vmap(agent.greedy)),
        jit(jax.vmap(q_of_greedy)),
        jit(jax.vmap(agent.init)),
    )


def _checked_arguments(checkpoint_dir, progress, wrappers):
    """``checkpoint_dir`` as the trainer keeps it (a URI, a ``Path`` or None), once the
    arguments of ``Trainer`` that its config does not check are checked."""
    if checkpoint_dir is not None and not isinstance(checkpoint_dir, str | os.PathLike):
        raise InputError(
            "checkpoint_dir must be a folder path or a URI (str or os.PathLike), got "
            f"{type(checkpoint_dir).__name__}"
        )
    if not isinstance(progress, bool):
        raise InputError(f"progress must be True or False, got {progress!r}")
    if callable(wrappers) or not isinstance(wrappers, Sequence):
        raise InputError(f"wrappers must be a sequence of callables env -> env, got {wrappers!r}")
    if checkpoint_dir is None or is_uri(checkpoint_dir):
        return checkpoint_dir
    return Path(checkpoint_dir)


def _initial_learner(init, seeds: Sequence[int]):
    """Each seed's initial learner state (stacked) and JAX key, both from ``key(seed)``."""
    keys = jax.vmap(jax.random.split)(jnp.stack([jax.random.key(s) for s in seeds]))
    # copies: online and target networks start equal but must not share buffers (donation)
    return jax.tree.map(jnp.copy, init(keys[:, 0])), keys[:, 1]


def _policy_env(cfg: ExperimentConfig, spec: TaskSpec, env_fn, wrappers) -> PolicyEnv:
    """The env a trained policy records: the task id, or ``env_fn``'s dotted path where
    another process can import it (no wrappers: they are not recorded)."""
    made_by = None if wrappers else (env_fn and factory_path(env_fn))
    registered = env_fn is None and not wrappers
    return PolicyEnv(
        name=cfg.env,
        id=cfg.env if registered else None,
        factory=made_by,
        obs_dim=spec.obs_dim,
        act_dim=spec.act_dim,
        action_low=tuple(float(x) for x in spec.low),
        action_high=tuple(float(x) for x in spec.high),
    )


class Trainer:
    """Trains ``cfg.seeds`` seeds of one config; ``run()`` returns the ``RunResult``.

    The options (``checkpoint_dir``, ``progress``, ``tensorboard_dir``, ``log_every``,
    ``env_fn``, ``wrappers``) and what resuming restores are in the module's docstring;
    ``policy()`` gives the trained actors as a ``Policy`` (act, save, evaluate).
    """

    def __init__(
        self,
        cfg: ExperimentConfig,
        *,
        env_fn=None,
        wrappers=(),
        checkpoint_dir: str | os.PathLike | None = None,
        progress: bool = False,
        tensorboard_dir: str | os.PathLike | None = None,
        log_every: int = 1000,
    ):
        check_config("cfg", cfg)
        checked_dir = _checked_arguments(checkpoint_dir, progress, wrappers)
        self.cfg = cfg
        tensorboard = None if tensorboard_dir is None else TensorBoardScalars(tensorboard_dir)
        self.make_env = functools.partial(build_env, cfg.env, env_fn, tuple(wrappers))
        self.envs = [self.make_env() for _ in range(cfg.seeds)]
        self.env_fn, self.wrappers = env_fn, tuple(wrappers)
        if env_fn is not None and cfg.env == DEFAULT_ENV:  # named by its env, not the default
            self.cfg = cfg = dataclasses.replace(cfg, env=env_label(self.envs[0]))
        self.spec: TaskSpec = env_spec(self.envs[0], cfg.env)
        cfg.check_memory(self.spec.obs_dim, self.spec.act_dim)  # before any allocation
        self.checkpoint_dir = checked_dir
        self._checkpoints = None if checkpoint_dir is None else CheckpointDir(checkpoint_dir)
        self._run_start = None  # when the run() in progress began (for wall_s)
        self.reports = RunReports(
            RunProgress(cfg.steps, warmup=cfg.warmup) if progress else None,
            tensorboard,
            check_int("log_every", log_every, minimum=1),
        )
        self.seeds = [cfg.seed + i for i in range(cfg.seeds)]
        programs = _programs(cfg.agent_key(), self.spec.obs_dim, self.spec.act_dim, fast_compile())
        self.agent, self._act, self._steps, self._greedy, q_of_greedy, init = programs
        self.evaluator = Evaluator(
            cfg,
            self.seeds,
            self.agent,
            self.make_env,
            self.spec.to_env,
            self._greedy,
            q_of_greedy,
            ci=tensorboard is not None,  # the CI of reuse_error: its reuse/ci_* scalars
        )

        self.obs = np.stack([env.reset(seed=s)[0] for env, s in zip(self.envs, self.seeds)])
        self.obs = self.obs.astype(np.float32)
        self.buffers = [
            make_buffer(cfg, self.spec, np.random.default_rng([s, 0])) for s in self.seeds
        ]
        self.warmup_rngs = [np.random.default_rng([s, 1]) for s in self.seeds]
        self.state, self.keys = _initial_learner(init, self.seeds)
        self.step = 0
        self.updates = 0
        self.pending = None  # (action, behavior_logp) chosen by the last compiled step
        self.episode_return = np.zeros(cfg.seeds)
        self.train_returns: list[list[float]] = [[] for _ in self.seeds]
        self.eval_steps: list[int] = []
        self.curves: dict[str, list] = {k: [] for k in EVAL_FIELDS}
        self.wall_s = 0.0
        self.last_metrics: dict = {}
        # seeds whose loss turned NaN or infinite: frozen there (no env steps, priorities
        # or evaluations), each with its entry in ``diverged``; the other seeds train on
        self.stopped = np.zeros(cfg.seeds, bool)
        self.diverged: list[dict] = []

    # ---- checkpoints -------------------------------------------------------------------

    @classmethod
    def resume(
        cls,
        checkpoint_dir: str | os.PathLike,
        *,
        env_fn=None,
        wrappers=(),
        progress: bool = False,
        tensorboard_dir: str | os.PathLike | None = None,
    ) -> Trainer:
        """The trainer saved in ``checkpoint_dir``, ready to ``run()`` on.

        Bit for bit on a MuJoCo task; see the class for others. A pickle is refused, never
        loaded.

        Args:
          checkpoint_dir: the folder or URI of the checkpoint.
          env_fn: the env factory the run was started with, if any.
          wrappers: the wrappers the run was started with.
          progress: show the progress line.
          tensorboard_dir: write TensorBoard scalars here, or None.

        Returns:
          The ``Trainer``, at the checkpoint's step.

        Raises:
          InputError: if there is no checkpoint, or it is damaged, of another format version,
            or not a checkpoint at all.
        """
        where = CheckpointDir(checkpoint_dir)
        ck = where.load()
        cfg = trainer_config(ck, where)
        self = cls(
            cfg,
            env_fn=env_fn,
            wrappers=wrappers,
            checkpoint_dir=checkpoint_dir,
            progress=progress,
            tensorboard_dir=tensorboard_dir,
        )
        load_trainer_state(self, ck, where)
        return self

    def save_checkpoint(self) -> Path | str:
        """Write the checkpoint (atomically: a reader sees this one or the one before).

        Returns:
          Where it went.
        """
        if self.checkpoint_dir is None:
            raise ValueError("no checkpoint_dir was given")
        self._checkpoints.save(trainer_state(self, self._wall_s_now()))
        return self._checkpoints.file

    # ---- the loop ----------------------------------------------------------------------

    def _behaviour_actions(self):
        if self.step < self.cfg.warmup:
            return warmup_actions(self.warmup_rngs, self.spec.act_dim)
        if self.pending is None:
            action, logp, self.keys = self._act(self.state, self.obs, self.keys)
            self.pending = (action, logp)
        action, logp = map(np.asarray, self.pending)
        self.pending = None
        return action, logp

    def _learn(self):
        batch, samples = sample_batch(self.buffers, self.cfg, self.step)
        actor_step = self.agent.is_actor_step(self.updates)
        self.state, self.keys, action, logp, metrics = self._steps[actor_step](
            self.state, batch, self.obs, self.keys
        )
        self.pending = (action, logp)
        self.last_metrics = metrics  # device arrays, (n_seeds, ...) each
        self.updates += 1
        names = [name for name in ("critic_loss", "actor_loss") if name in metrics]
        stop_non_finite(
            dict(zip(names, jax.device_get([metrics[n] for n in names]))),
            self.stopped,
            self.diverged,
            seeds=self.seeds,
            step=self.step,
            updates=self.updates,
            eval_steps=self.eval_steps,
            checkpoint=self._checkpoints,
        )
        if self.cfg.replay == "per":
            update_priorities(self.buffers, samples, metrics["td_error"], self.stopped)

    def evaluate(self) -> dict[str, np.ndarray]:
        """Deterministic test episodes and the reuse error (Sec. 4.3), one value per seed.

        Returns:
          ``{field: one value per seed}`` for each of ``EVAL_FIELDS`` (with TensorBoard,
          also the CI of ``reuse_error``).
        """
        index = len(self.eval_steps)
        return self.evaluator(self.state, self.buffers, self.stopped, index, self.step)

    def run(self, until: int | None = None) -> RunResult:
        """Train to ``cfg.steps``, or stop after step ``until``.

        A NaN or infinite loss stops its seed (``result().diverged``) and the others go on;
        once every seed has stopped this raises ``NonFiniteLossError``, and ``result()`` holds
        the evaluations before.

        Args:
          until: stop after this step (e.g. to test resuming), or None.

        Returns:
          ``result()``.
        """
        c = self.cfg
        stop = c.steps if until is None else min(until, c.steps)
        start = self._run_start = _clock()
        self.reports.begin(self.train_returns)
        try:
            while self.step < stop:
                self._one_step()
        finally:  # a NaN loss too: result() has the right wall time
            self.wall_s += _clock() - start
            self._run_start = None
            self.reports.close(self.step, self.steps_per_s)
        return self.result()

    def _one_step(self) -> None:
        c = self.cfg
        action, logp = self._behaviour_actions()
        self.obs = step_envs(
            self.envs,
            self.buffers,
            self.obs,
            action,
            logp,
            stopped=self.stopped,
            episode_return=self.episode_return,
            train_returns=self.train_returns,
            to_env=self.spec.to_env,
        )
        self.step += 1
        learns = self.step >= c.warmup
        if learns:
            self._learn()
        last = self.step == c.steps
        metrics = self.last_metrics if learns else None
        self.reports.stepped(self.step, last, self.seeds, self.train_returns, metrics)
        if self.step % c.eval_every == 0 or last:
            self._record_evaluation()
        if self.checkpoint_dir is not None and c.checkpoint_every:
            if self.step % c.checkpoint_every == 0:
                self.save_checkpoint()
        self.reports.after_step(self.step, self.steps_per_s)

    def _record_evaluation(self) -> None:
        ev = self.evaluate()
        self.eval_steps.append(self.step)
        for name in EVAL_FIELDS:
            self.curves[name].append(ev[name])
        self.reports.evaluated(self.step, ev, self.seeds, self.steps_per_s)
        if self.checkpoint_dir is not None and self.cfg.checkpoint_every is None:
            self.save_checkpoint()

    def _wall_s_now(self) -> float:
        """The wall time of training so far, the ``run()`` in progress included."""
        wall_s = self.wall_s
        if self._run_start is not None:
            wall_s += _clock() - self._run_start
        return wall_s

    def steps_per_s(self) -> float:
        """The run's speed so far (the function ``steps_per_s``), this ``run()`` included.

        Returns:
          Each seed's steps over the wall time of training, per second.
        """
        return steps_per_s(self.step, self._wall_s_now())

    def policy(self, seed: int | None = None) -> Policy:
        """The trained actors as a ``Policy`` (a copy: training on changes it no more).

        Args:
          seed: one of the trainer's seeds, for that seed's actor alone (None: every
            seed's).

        Returns:
          The ``Policy``; it records the env: the task id, or with ``env_fn`` its dotted
          path where another process can import it (no wrappers: they are not recorded).
        """
        env = _policy_env(self.cfg, self.spec, self.env_fn, self.wrappers)
        policy = Policy(self.cfg, self.seeds, self.state.actor, env=env)
        return policy if seed is None else policy.for_seed(seed)

    def result(self) -> RunResult:
        """The run so far as plain data: config, seeds, evaluation curves, divergences, speed.

        Returns:
          The ``RunResult``.
        """
        curves = {
            k: (np.stack(v, axis=1) if v else np.zeros((self.cfg.seeds, 0)))
            for k, v in self.curves.items()
        }
        return RunResult(
            config=self.cfg,
            seeds=list(self.seeds),
            eval_steps=list(self.eval_steps),
            curves=curves,
            wall_s=self.wall_s,
            steps_per_s=steps_per_s(self.step, self.wall_s),
            git_revision=git_revision(),
            diverged=list(self.diverged),
            policy=self.policy(),
        )


def train(cfg: ExperimentConfig, **kwargs) -> RunResult:
    """Train ``cfg`` to the end.

    Args:
      cfg: the run's config.
      **kwargs: passed to ``Trainer``.

    Returns:
      The ``RunResult``.
    """
    return Trainer(cfg, **kwargs).run()
