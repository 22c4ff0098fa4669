"""The training loop: N seeds stepped together, one vmapped compiled update for all.

Per environment step (after the random warm-up), one compiled call does the gradient
update *and* picks the next behaviour action with the updated actor, so the host loop is
``env.step -> buffer.add -> buffer.sample -> step_fn -> update_priorities``. Each seed owns
its environment, buffer (with its own ``np.random.Generator``), warm-up generator and JAX
key, so a seed trained alone or in a batch follows the same course (the update is always
vmapped, also for one seed); the numbers agree to float rounding, not bit for bit, since XLA
may order a reduction differently for another batch size.

Every ``eval_every`` steps: ``eval_episodes`` deterministic test episodes per seed, and
the actor-critic reuse error of Sec. 4.3: mean ``Q(s, pi(s))`` over buffer states minus the
discounted Monte-Carlo return of the test episodes (``reuse_error``), and the same with
``Q`` at the test episodes' initial states (``reuse_error_init``).

Checkpoints hold parameters, optimiser states, buffers, every RNG, the environments'
exact MuJoCo state and the curves; resuming continues bit for bit.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import json
import math
import os
import pickle
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from biris._provenance import git_revision
from biris.agents.common import Batch, fast_compile, jit
from biris.agents.config import ExperimentConfig
from biris.agents.envs import TaskSpec, make_env, restore, snapshot, supports_snapshot, task_spec
from biris.agents.networks import uniform_log_density
from biris.agents.sac import make_sac
from biris.agents.td3 import make_td3
from biris.buffers import PrioritizedReplayBuffer, ReplayBuffer
from biris.errors import InputError

CHECKPOINT_FILE = "checkpoint.pkl"
EVAL_FIELDS = (
    "return_mean",
    "return_std",
    "q_buffer",
    "q_init",
    "mc_return",
    "reuse_error",
    "reuse_error_init",
)


class NonFiniteLossError(FloatingPointError):
    """A loss became NaN or infinite; the message names the seed and the step, and so do
    the attributes ``seed``, ``loss`` (its name), ``value``, ``step`` and ``update``. A
    trainer of several seeds stops that seed there and trains the others on; it raises
    this once no seed is left, with the evaluations done before in ``Trainer.result()``."""

    def __init__(self, message: str, *, seed=None, loss=None, value=None, step=None,
                 update=None):  # fmt: skip
        super().__init__(message)
        self.seed, self.loss, self.value, self.step, self.update = seed, loss, value, step, update

    def record(self, eval_steps: Sequence[int]) -> dict:
        """What a seed that stopped here records (an entry of ``RunResult.diverged`` and
        of a sweep job's ``info["diverged"]``), given the evaluations it made before."""
        return {
            "seed": self.seed,
            "seeds": [self.seed],
            "loss": self.loss,
            "value": str(self.value),
            "step": self.step,
            "update": self.update,
            "last_eval": eval_steps[-1] if len(eval_steps) else None,
        }


def make_agent(cfg: ExperimentConfig, obs_dim: int, act_dim: int):
    return (make_sac if cfg.algo == "sac" else make_td3)(cfg, obs_dim, act_dim)


@dataclass
class RunResult:
    """Evaluation curves of one run: ``curves[name]`` has shape (n_seeds, n_evals), NaN
    where a seed has no evaluation (it stopped on a NaN loss before that step; each such
    stop is one dict of ``diverged``, its ``seeds`` the seeds it stopped)."""

    config: ExperimentConfig
    seeds: list[int]
    eval_steps: list[int]
    curves: dict[str, np.ndarray]
    wall_s: float = 0.0
    steps_per_s: float = 0.0
    git_revision: str | None = None
    diverged: list[dict] = field(default_factory=list)

    def learned(self) -> np.ndarray:
        """Which evaluations come after the random warm-up (step > warmup): those of an
        actor that has learned. The ones before test the untrained actor, the same for
        every variant of a seed; on Ant-v5 it stands still and scores ~980, more than
        most runs there reach by 100k steps, so the figures leave them out."""
        return np.asarray(self.eval_steps, dtype=np.int64) > self.config.resolve().warmup

    def complete(self) -> tuple[list[int], np.ndarray]:
        """The evaluations after the warm-up that every seed reached: (steps,
        return_mean[:, those])."""
        r = np.asarray(self.curves["return_mean"])
        keep = ~np.isnan(r).any(axis=0) & self.learned()
        return [t for t, k in zip(self.eval_steps, keep) if k], r[:, keep]

    def table2_figure(self) -> tuple[float, float]:
        """Tianshou's figure: max over evaluations of the across-seed mean return, with the
        across-seed std at that evaluation (over the evaluations after the warm-up that
        every seed reached)."""
        _, r = self.complete()
        if not r.shape[1]:
            return math.nan, math.nan
        mean = r.mean(axis=0)
        k = int(np.argmax(mean))
        return float(mean[k]), float(r[:, k].std())

    def best_per_seed(self) -> tuple[float, float]:
        """Each seed's best evaluation (of those after the warm-up it reached), then mean
        and std over seeds."""
        best = self.best()
        return float(best.mean()), float(best.std())

    def best(self) -> np.ndarray:
        """Each seed's best evaluation return, over the evaluations after the warm-up that
        it reached."""
        r = np.asarray(self.curves["return_mean"])[:, self.learned()]
        return np.array([row[~np.isnan(row)].max() if (~np.isnan(row)).any() else math.nan
                         for row in r])  # fmt: skip

    def to_json(self) -> dict:
        return {
            "config": dataclasses.asdict(self.config),
            "name": self.config.name,
            "seeds": self.seeds,
            "eval_steps": self.eval_steps,
            "curves": {k: np.asarray(v).tolist() for k, v in self.curves.items()},
            "wall_s": self.wall_s,
            "steps_per_s": self.steps_per_s,
            "git_revision": self.git_revision,
            "diverged": self.diverged,
        }

    def save(self, path: str | os.PathLike) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1))


class _Scalars:
    """TensorBoard scalars, one writer (run folder ``seed_<s>``) per seed."""

    def __init__(self, root: str | os.PathLike):
        try:
            from tensorboardX import SummaryWriter
        except ImportError:
            raise InputError(
                "TensorBoard scalars need tensorboardX: python -m pip install -e '.[tensorboard]'"
            ) from None
        self.root = Path(root)
        self._writer = SummaryWriter
        self.writers: dict[int, object] = {}

    def write(self, seeds, step: int, ev: dict, metrics: dict, steps_per_s: float) -> None:
        for i, s in enumerate(seeds):
            if s not in self.writers:
                self.writers[s] = self._writer(str(self.root / f"seed_{s}"))
            w = self.writers[s]
            for name, values in ev.items():
                w.add_scalar(f"eval/{name}", float(np.asarray(values)[i]), step)
            for name, values in metrics.items():
                v = np.asarray(values)
                if v.ndim >= 1 and v.shape[0] == len(seeds):
                    w.add_scalar(f"train/{name}", float(np.mean(v[i])), step)
            w.add_scalar("perf/steps_per_s", steps_per_s, step)

    def flush(self) -> None:
        for w in self.writers.values():
            w.flush()


@dataclass
class _Progress:
    """A one-line progress display: steps/s over the last ``window_s`` seconds (so the fast
    warm-up does not inflate the rate and the ETA of the learning phase), ETA, last eval."""

    total: int
    stream: object = None
    every_s: float = 1.0
    window_s: float = 30.0
    start: float = field(default_factory=time.perf_counter)
    last: float = 0.0
    start_step: int = 0
    last_eval: str = "-"
    history: collections.deque = field(default_factory=collections.deque)

    def __call__(self, step: int, force: bool = False) -> None:
        now = time.perf_counter()
        if not self.history:
            self.history.append((self.start, self.start_step))
        if not force and now - self.last < self.every_s:
            return
        self.last = now
        self.history.append((now, step))
        while len(self.history) > 2 and now - self.history[1][0] >= self.window_s:
            self.history.popleft()
        t0, step0 = self.history[0]
        rate = (step - step0) / max(now - t0, 1e-9)
        eta = (self.total - step) / rate if rate > 0 else math.inf
        eta_s = "?" if not math.isfinite(eta) else time.strftime("%H:%M:%S", time.gmtime(eta))
        line = (
            f"\rstep {step}/{self.total} | {rate:.0f} steps/s | ETA {eta_s} | "
            f"last eval {self.last_eval}"
        )
        print(line, end="", file=self.stream or sys.stderr, flush=True)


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
        return jnp.mean(agent.q_value(state, obs, agent.greedy(state, obs)))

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


class Trainer:
    """Trains ``cfg.seeds`` seeds of one config; ``run()`` returns the ``RunResult``.

    ``checkpoint_dir``: where ``checkpoint.pkl`` is written (every ``checkpoint_every``
    steps, else at each evaluation); ``Trainer.resume(dir)`` continues from it.
    ``progress=True`` prints a progress line (steps/s, ETA, last evaluation) to stderr.
    ``tensorboard_dir``: write TensorBoard scalars there (one run folder per seed, needs
    ``tensorboardX``): the evaluation fields, the last update's losses, and steps/s.
    """

    def __init__(
        self,
        cfg: ExperimentConfig,
        *,
        checkpoint_dir: str | os.PathLike | None = None,
        progress: bool = False,
        tensorboard_dir: str | os.PathLike | None = None,
    ):
        self.cfg = cfg = cfg.validate()
        self.tensorboard = None if tensorboard_dir is None else _Scalars(tensorboard_dir)
        self.spec: TaskSpec = task_spec(cfg.env)
        cfg.check_memory(self.spec.obs_dim, self.spec.act_dim)  # before any allocation
        self.checkpoint_dir = None if checkpoint_dir is None else Path(checkpoint_dir)
        self.progress = _Progress(cfg.steps) if progress else None
        self.seeds = [cfg.seed + i for i in range(cfg.seeds)]
        programs = _programs(cfg.agent_key(), self.spec.obs_dim, self.spec.act_dim, fast_compile())
        self.agent, self._act, self._steps, self._greedy, self._q_of_greedy, init = programs

        self.envs = [make_env(cfg.env) for _ in self.seeds]
        if self.checkpoint_dir is not None and not supports_snapshot(self.envs[0]):
            raise InputError(f"checkpoints support MuJoCo tasks only, not {cfg.env!r}")
        self.obs = np.stack([env.reset(seed=s)[0] for env, s in zip(self.envs, self.seeds)])
        self.obs = self.obs.astype(np.float32)
        self.buffers = [self._make_buffer(np.random.default_rng([s, 0])) for s in self.seeds]
        self.warmup_rngs = [np.random.default_rng([s, 1]) for s in self.seeds]
        keys = jax.vmap(jax.random.split)(jnp.stack([jax.random.key(s) for s in self.seeds]))
        # copies: online and target networks start equal but must not share buffers (donation)
        self.state = jax.tree.map(jnp.copy, init(keys[:, 0]))
        self.keys = keys[:, 1]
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

    # ---- construction ------------------------------------------------------------------

    def _make_buffer(self, rng):
        c, s = self.cfg, self.spec
        if c.replay == "per":
            return PrioritizedReplayBuffer(
                c.buffer_size, s.obs_dim, s.act_dim, rng, alpha=c.per_alpha, beta=c.per_beta,
                eps=c.per_eps,
            )  # fmt: skip
        return ReplayBuffer(c.buffer_size, s.obs_dim, s.act_dim, rng)

    # ---- checkpoints -------------------------------------------------------------------

    @classmethod
    def resume(
        cls,
        checkpoint_dir: str | os.PathLike,
        *,
        progress: bool = False,
        tensorboard_dir: str | os.PathLike | None = None,
    ) -> Trainer:
        path = Path(checkpoint_dir) / CHECKPOINT_FILE
        if not path.is_file():
            raise InputError(f"no checkpoint to resume: {path} does not exist")
        with open(path, "rb") as f:
            ck = pickle.load(f)
        self = cls(ck["config"], checkpoint_dir=checkpoint_dir, progress=progress,
                   tensorboard_dir=tensorboard_dir)  # fmt: skip
        self.state = jax.tree.map(jnp.array, ck["state"])
        self.keys = jax.random.wrap_key_data(jnp.asarray(ck["keys"]))
        for env, snap in zip(self.envs, ck["envs"]):
            restore(env, snap)
        for name in ("obs", "buffers", "warmup_rngs", "step", "updates", "episode_return",
                     "train_returns", "eval_steps", "curves", "wall_s"):  # fmt: skip
            setattr(self, name, ck[name])
        self.pending = ck["pending"]
        # checkpoints written before seeds could stop singly lack these: none had stopped
        self.stopped = ck.get("stopped", self.stopped)
        self.diverged = ck.get("diverged", self.diverged)
        if self.progress is not None:
            self.progress.start_step = self.step
        return self

    def save_checkpoint(self) -> Path:
        if self.checkpoint_dir is None:
            raise ValueError("no checkpoint_dir was given")
        self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        ck = {
            "config": self.cfg,
            "state": jax.device_get(self.state),
            "keys": np.asarray(jax.random.key_data(self.keys)),
            "envs": [snapshot(env) for env in self.envs],
            "pending": None if self.pending is None else tuple(map(np.asarray, self.pending)),
        }
        for name in ("obs", "buffers", "warmup_rngs", "step", "updates", "episode_return",
                     "train_returns", "eval_steps", "curves", "wall_s", "stopped",
                     "diverged"):  # fmt: skip
            ck[name] = getattr(self, name)
        path = self.checkpoint_dir / CHECKPOINT_FILE
        tmp = path.with_suffix(".tmp")
        with open(tmp, "wb") as f:
            pickle.dump(ck, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
        return path

    # ---- the loop ----------------------------------------------------------------------

    def _behaviour_actions(self):
        c = self.cfg
        if self.step < c.warmup:
            a = np.stack([r.uniform(-1.0, 1.0, self.spec.act_dim) for r in self.warmup_rngs])
            return a.astype(np.float32), np.full(c.seeds, uniform_log_density(self.spec.act_dim))
        if self.pending is None:
            action, logp, self.keys = self._act(self.state, self.obs, self.keys)
            self.pending = (action, logp)
        action, logp = map(np.asarray, self.pending)
        self.pending = None
        return action, logp

    def _env_step(self, action, logp):
        next_obs = np.empty_like(self.obs)
        for i, (env, buf) in enumerate(zip(self.envs, self.buffers)):
            if self.stopped[i]:  # its actions come from NaN weights: its env stays put
                next_obs[i] = self.obs[i]
                continue
            o2, r, term, trunc, _ = env.step(self.spec.to_env(action[i]))
            buf.add(self.obs[i], action[i], r, o2, float(term), logp[i])
            self.episode_return[i] += r
            if term or trunc:
                self.train_returns[i].append(float(self.episode_return[i]))
                self.episode_return[i] = 0.0
                o2, _ = env.reset()
            next_obs[i] = o2
        self.obs = next_obs

    def _learn(self):
        c = self.cfg
        if c.replay == "per":
            beta = c.per_beta + (c.per_beta_final - c.per_beta) * min(1.0, self.step / c.steps)
            for buf in self.buffers:
                buf.beta = beta
        samples = [buf.sample(c.batch_size) for buf in self.buffers]
        # numpy arrays straight into the compiled step: jit's own transfer is the cheapest
        batch = Batch(
            *(np.stack([s[0][k] for s in samples]) for k in range(6)),
            weight=np.stack([s[2] for s in samples]),
        )
        actor_step = self.agent.is_actor_step(self.updates)
        self.state, self.keys, action, logp, metrics = self._steps[actor_step](
            self.state, batch, self.obs, self.keys
        )
        self.pending = (action, logp)
        self.last_metrics = metrics  # device arrays, (n_seeds, ...) each
        self.updates += 1
        losses = [name for name in ("critic_loss", "actor_loss") if name in metrics]
        for name, values in zip(losses, jax.device_get([metrics[n] for n in losses])):
            for i in np.flatnonzero(~np.isfinite(values) & ~self.stopped):
                self._non_finite(name, i, values[i])
        if c.replay == "per":
            td = np.asarray(metrics["td_error"])
            for i, (buf, (_, idx, _), td_i) in enumerate(zip(self.buffers, samples, td)):
                if not self.stopped[i]:
                    buf.update_priorities(idx, td_i)

    def _non_finite(self, name, i, value):
        """Stop seed ``i`` (its entry in ``diverged``); raise once every seed has stopped."""
        ck = self.checkpoint_dir / CHECKPOINT_FILE if self.checkpoint_dir else None
        where = f"last good checkpoint: {ck}" if ck and ck.is_file() else "no checkpoint"
        err = NonFiniteLossError(
            f"seed {self.seeds[i]}: {name} became {value} at step {self.step} "
            f"(update {self.updates}); {where}",
            seed=int(self.seeds[i]),
            loss=name,
            value=float(value),
            step=int(self.step),
            update=int(self.updates),
        )
        self.stopped[i] = True
        self.diverged.append(err.record(self.eval_steps))
        if self.stopped.all():
            raise err

    def evaluate(self) -> dict[str, np.ndarray]:
        """Deterministic test episodes and the reuse error, one value per seed."""
        c = self.cfg
        n, e = c.seeds, c.eval_episodes
        if not hasattr(self, "_eval_envs"):
            self._eval_envs = [[make_env(c.env) for _ in range(e)] for _ in range(n)]
        k = len(self.eval_steps)
        obs = np.zeros((n, e, self.spec.obs_dim), np.float32)
        for i, s in enumerate(self.seeds):
            for j in range(e):
                seed = int(np.random.SeedSequence([s, 2, k, j]).generate_state(1)[0])
                obs[i, j] = self._eval_envs[i][j].reset(seed=seed)[0]
        init_obs = obs.copy()
        ret = np.zeros((n, e))
        disc = np.zeros((n, e))
        discount = np.ones((n, e))
        alive = ~self.stopped[:, None].repeat(e, axis=1)  # a stopped seed has no evaluation
        while alive.any():
            actions = np.asarray(self._greedy(self.state, jnp.asarray(obs)))
            for i in range(n):
                for j in np.flatnonzero(alive[i]):
                    o2, r, term, trunc, _ = self._eval_envs[i][j].step(
                        self.spec.to_env(actions[i, j])
                    )
                    ret[i, j] += r
                    disc[i, j] += discount[i, j] * r
                    discount[i, j] *= c.gamma
                    obs[i, j] = o2
                    alive[i, j] = not (term or trunc)
        size = len(self.buffers[0])
        idx = np.unique(np.linspace(0, size - 1, min(c.reuse_states, size)).astype(np.int64))
        buffer_obs = np.stack([buf.obs[idx] for buf in self.buffers])
        q_buffer = np.asarray(self._q_of_greedy(self.state, jnp.asarray(buffer_obs)))
        q_init = np.asarray(self._q_of_greedy(self.state, jnp.asarray(init_obs)))
        mc = disc.mean(axis=1)
        out = {
            "return_mean": ret.mean(axis=1),
            "return_std": ret.std(axis=1),
            "q_buffer": q_buffer,
            "q_init": q_init,
            "mc_return": mc,
            "reuse_error": q_buffer - mc,
            "reuse_error_init": q_init - mc,
        }
        if self.stopped.any():
            out = {k: np.where(self.stopped, np.nan, v) for k, v in out.items()}
        return out

    def run(self, until: int | None = None) -> RunResult:
        """Train to ``cfg.steps`` (or stop after step ``until``, e.g. to test resuming).
        A NaN or infinite loss stops its seed (``result().diverged``) and the others go on;
        once every seed has stopped this raises ``NonFiniteLossError``, and ``result()``
        holds the evaluations before."""
        c = self.cfg
        stop = c.steps if until is None else min(until, c.steps)
        start = time.perf_counter()
        try:
            while self.step < stop:
                self._one_step(start)
        finally:  # a NaN loss too: result() has the right wall time
            self.wall_s += time.perf_counter() - start
        if self.tensorboard is not None:
            self.tensorboard.flush()
        if self.progress is not None:
            self.progress(self.step, force=True)
            print(file=self.progress.stream or sys.stderr)
        return self.result()

    def _one_step(self, start: float) -> None:
        c = self.cfg
        action, logp = self._behaviour_actions()
        self._env_step(action, logp)
        self.step += 1
        if self.step >= c.warmup:
            self._learn()
        if self.step % c.eval_every == 0 or self.step == c.steps:
            ev = self.evaluate()
            self.eval_steps.append(self.step)
            for name in EVAL_FIELDS:
                self.curves[name].append(ev[name])
            if self.progress is not None:
                self.progress.last_eval = f"{np.nanmean(ev['return_mean']):.1f}"
            if self.tensorboard is not None:
                rate = self.step / (self.wall_s + time.perf_counter() - start)
                self.tensorboard.write(self.seeds, self.step, ev, self.last_metrics, rate)
            if self.checkpoint_dir is not None and c.checkpoint_every is None:
                self.save_checkpoint()
        if (self.checkpoint_dir is not None and c.checkpoint_every
                and self.step % c.checkpoint_every == 0):  # fmt: skip
            self.save_checkpoint()
        if self.progress is not None:
            self.progress(self.step)

    def result(self) -> RunResult:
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
            steps_per_s=self.step / self.wall_s if self.wall_s > 0 else 0.0,
            git_revision=git_revision(),
            diverged=list(self.diverged),
        )


def train(cfg: ExperimentConfig, **kwargs) -> RunResult:
    """Train ``cfg`` to the end (``kwargs`` as for ``Trainer``)."""
    return Trainer(cfg, **kwargs).run()
