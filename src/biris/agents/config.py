"""One typed config per experiment: algorithm x replay x BIRIS, task, budget and seeds.

Defaults are those of Tianshou's MuJoCo examples, which the paper built on: 256x256 MLPs,
batch 256, buffer 1M, gamma 0.99, tau 0.005, one update per environment step; SAC with
lr 1e-3, a fixed entropy coefficient 0.2 and 10k random warm-up steps; TD3 with lr 3e-4,
25k warm-up steps, exploration noise 0.1, target policy noise 0.2 clipped at 0.5 and an
actor delay of 2 (noises in units of the action half-range). Fields left ``None`` take
the algorithm's default when the config is made; the warm-up's scales with a short run
(``default_warmup``: at most 10% of the steps), while the Table 2 sweep files set
Tianshou's explicitly.

BIRIS is on when ``biris_alpha > 0``. ``DEFAULT_BIRIS_ALPHA = 0.05`` is what
``table2_configs`` uses: the paper found 0.01, 0.05 and 0.1 alike (TD3 on HalfCheetah).
"""

from __future__ import annotations

import dataclasses
import numbers
import types
import typing
from dataclasses import dataclass
from typing import Literal, get_args

from biris._checks import F32_MAX, MAX_LR, check_int, check_real
from biris.agents.memory import MemoryNeeds, check_counts
from biris.errors import InputError

DEFAULT_BIRIS_ALPHA = 0.05
"""The alpha of ``table2_configs``: the paper found 0.01, 0.05 and 0.1 alike (TD3)."""
BirisSpace = Literal["action", "pre-tanh"]
"""Where SAC+BIRIS clips its densities (``ExperimentConfig.biris_space``)."""
BIRIS_SPACES = get_args(BirisSpace)
"""The values of ``BirisSpace``: ``"action"`` (the paper's formula) and ``"pre-tanh"``."""
PAPER_TASKS = (
    "Ant-v5",
    "HalfCheetah-v5",
    "Humanoid-v5",
    "Walker2d-v5",
    "InvertedPendulum-v5",
    "Hopper-v5",
)
"""Gymnasium MuJoCo v5 tasks (Table 2 has the first five; Hopper is extra)."""
MAX_HIDDEN = 1 << 16
"""The widest hidden layer taken: a 65536 x 65536 float32 kernel alone is 16 GiB."""


def check_hidden(hidden) -> tuple[int, ...]:
    """The hidden layer widths, checked: one or more integers in [1, MAX_HIDDEN].

    Args:
      hidden: the widths, a tuple or list.

    Returns:
      The widths as a tuple of ints. InputError naming ``hidden`` otherwise.
    """
    allowed = f"one or more integer widths in [1, {MAX_HIDDEN}]"
    if isinstance(hidden, str | bytes) or not isinstance(hidden, tuple | list) or not hidden:
        raise InputError(f"hidden must be {allowed}, got {hidden!r}")
    for h in hidden:
        if isinstance(h, bool) or not isinstance(h, numbers.Integral) or not 1 <= h <= MAX_HIDDEN:
            raise InputError(f"hidden must be {allowed}, got {tuple(hidden)!r}")
    return tuple(int(h) for h in hidden)


@dataclass(frozen=True)
class BirisSettings:
    """What the BIRIS term of an actor loss reads (``ExperimentConfig.biris`` gives a
    config's): off when ``alpha`` is 0."""

    alpha: float = 0.0
    """Weight of alpha * L_BR in the actor loss."""
    beta: float = -1.0
    """SAC: log pi_hat is clipped to [beta, 0] (the paper's formula)."""
    clip: bool = True
    """SAC: apply that clip (False: the plain ratio)."""
    space: BirisSpace = "action"
    """SAC: clip the densities of the action or of u = atanh(a)."""
    sigma: float = 1.0
    """TD3: sigma of the Gaussian ratio (1 = the paper's formula)."""


NO_BIRIS = BirisSettings()
"""BIRIS off (alpha 0), the loss factories' default."""

_ALGO_DEFAULTS = {
    "sac": {"actor_lr": 1e-3, "critic_lr": 1e-3, "warmup": 10_000},
    "td3": {"actor_lr": 3e-4, "critic_lr": 3e-4, "warmup": 25_000},
}


def default_warmup(algo: str, steps: int, batch_size: int) -> int:
    """The warm-up when none is given.

    Tianshou's (10k random steps for SAC, 25k for TD3), or 10% of the run if that is less,
    but at least one batch. A run of 1M steps keeps Tianshou's; one of 20k steps learns
    after 2k.

    Args:
      algo: ``"sac"`` or ``"td3"``.
      steps: environment steps per seed.
      batch_size: transitions per gradient step.

    Returns:
      The number of uniform random steps before learning starts.
    """
    tianshou = _ALGO_DEFAULTS[algo]["warmup"]
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        return tianshou  # the config's check names the bad --steps
    return min(tianshou, max(steps // 10, batch_size if isinstance(batch_size, int) else 0))


def _json_field(where: str, value, hint):
    """``value`` (parsed JSON) as the type ``hint`` of a config field, or InputError."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = typing.get_args(hint)
        if value is None and type(None) in args:
            return None
        (hint,) = [a for a in args if a is not type(None)]
    if typing.get_origin(hint) is Literal:
        allowed = typing.get_args(hint)
        if value not in allowed or not isinstance(value, str):
            raise InputError(
                f"{where} must be one of {', '.join(map(repr, allowed))}, got {value!r}"
            )
        return value
    if hint is bool:
        ok, what = isinstance(value, bool), "true or false"
    elif hint is int:
        ok, what = isinstance(value, int) and not isinstance(value, bool), "an integer"
    elif hint is float:
        ok, what = isinstance(value, int | float) and not isinstance(value, bool), "a number"
        try:
            value = float(value) if ok else value
        except OverflowError:  # an integer beyond the float range
            ok = False
    elif hint is str:
        ok, what = isinstance(value, str), "a string"
    else:  # hidden: tuple[int, ...], a list in JSON
        ok, what = isinstance(value, list), "a list of integer widths"
        value = tuple(value) if ok else value
    if not ok:
        raise InputError(f"{where} must be {what}, got {value!r}")
    return value


# The fields as given, unchecked, ``None`` where the algorithm's default applies: what the
# command line parses (``biris train``), so that a bad value is said after parsing, as
# every other command's. ``ExperimentConfig`` is the same run resolved and checked.
@dataclass(frozen=True)
class ExperimentFields:
    """A training run of one algorithm x replay x BIRIS setting on one task, N seeds."""

    algo: Literal["sac", "td3"] = "sac"
    """Off-policy algorithm."""
    replay: Literal["uniform", "per"] = "uniform"
    """Uniform replay or proportional prioritized replay (sum tree)."""
    biris_alpha: float = 0.0
    """BIRIS weight alpha of the L_BR term in the actor loss (0 = BIRIS off; >= 0)."""
    env: str = "HalfCheetah-v5"
    """Gymnasium task id (needs Box observation and action spaces)."""
    steps: int = 1_000_000
    """Environment steps per seed (warm-up included)."""
    seeds: int = 1
    """Number of seeds trained together in this process (one vmapped update)."""
    seed: int = 0
    """First seed; the run trains seeds seed, seed+1, ..., seed+seeds-1."""

    # shared by SAC and TD3
    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of actor and critics."""
    batch_size: int = 256
    """Transitions per gradient step."""
    buffer_size: int = 1_000_000
    """Replay capacity per seed."""
    gamma: float = 0.99
    """Discount factor, in [0, 1]."""
    tau: float = 0.005
    """Polyak rate of the target networks, in (0, 1]."""
    actor_lr: float | None = None
    """Actor learning rate (None: 1e-3 for SAC, 3e-4 for TD3)."""
    critic_lr: float | None = None
    """Critic learning rate (None: 1e-3 for SAC, 3e-4 for TD3)."""
    warmup: int | None = None
    """Uniform random steps before learning starts (None: Tianshou's 10k for SAC and 25k for
    TD3, or 10% of --steps if less, but at least --batch-size)."""

    # SAC
    entropy_coef: float = 0.2
    """SAC entropy coefficient (the initial value when --auto-entropy)."""
    auto_entropy: bool = False
    """SAC: tune the entropy coefficient towards entropy -act_dim."""
    alpha_lr: float = 3e-4
    """SAC: learning rate of log(entropy coefficient) when --auto-entropy."""
    biris_beta: float = -1.0
    """SAC+BIRIS: log pi_hat is clipped to [beta, 0] (beta <= 0; the paper's default -1)."""
    biris_clip: bool = True
    """SAC+BIRIS: apply the [beta, 0] clip (the paper's formula); off gives the plain ratio."""
    biris_space: BirisSpace = "action"
    """SAC+BIRIS: where the [beta, 0] clip acts: 'action' (densities on the box, the paper's
    formula) or 'pre-tanh' (densities of u = atanh(a): the tanh Jacobian is taken out of
    both before the clip); docs/results.md, "SAC+BIRIS collapse", compares them."""

    # TD3
    exploration_noise: float = 0.1
    """TD3: std of the Gaussian exploration noise."""
    policy_noise: float = 0.2
    """TD3: std of the target policy smoothing noise."""
    noise_clip: float = 0.5
    """TD3: the smoothing noise is clipped to +-noise_clip."""
    actor_delay: int = 2
    """TD3: one actor (and target) update every actor_delay critic updates."""
    biris_sigma: float = 1.0
    """TD3+BIRIS: sigma of the Gaussian ratio (1 = the paper's formula; 0.1 = the true noise)."""

    # prioritized replay
    per_alpha: float = 0.6
    """PER priority exponent (p = (|TD| + eps)^alpha)."""
    per_beta: float = 0.4
    """PER importance-weight exponent at the first update, annealed linearly ..."""
    per_beta_final: float = 1.0
    """... to this value at the last step."""
    per_eps: float = 1e-6
    """PER: added to |TD| so every priority is positive."""

    # evaluation and checkpoints
    eval_every: int = 5_000
    """Evaluate every this many steps (and at the last step)."""
    eval_episodes: int = 10
    """Deterministic test episodes per evaluation."""
    reuse_states: int = 1_000
    """Buffer states (evenly spaced) for mean Q(s, pi(s)) in the reuse error (Sec. 4.3)."""
    checkpoint_every: int | None = None
    """Write a checkpoint every this many steps (None: only with a checkpoint directory, at
    the evaluations)."""


@dataclass(frozen=True)
class ExperimentConfig(ExperimentFields, MemoryNeeds):
    """A training run of one algorithm x replay x BIRIS setting on one task, N seeds,
    resolved and checked when it is made.

    A field given ``None`` (``actor_lr``, ``critic_lr``, ``warmup``) holds the algorithm's
    default (``default_warmup`` for the warm-up) from then on; ``checkpoint_every`` keeps
    its ``None``. A field out of range raises ``InputError`` naming it, as does a config
    whose counts do not fit in memory.
    """

    def __post_init__(self):
        if self.algo not in _ALGO_DEFAULTS:
            raise InputError(f"algo must be one of 'sac', 'td3', got {self.algo!r}")
        for name, default in _ALGO_DEFAULTS[self.algo].items():
            if getattr(self, name) is None:
                if name == "warmup":
                    default = default_warmup(self.algo, self.steps, self.batch_size)
                object.__setattr__(self, name, default)  # frozen: set once, here
        _check_fields(self)

    @classmethod
    def of(cls, fields: ExperimentFields) -> ExperimentConfig:
        """The config of a run given as ``ExperimentFields`` (the command line's).

        Args:
          fields: the run's fields, as given.

        Returns:
          The ``ExperimentConfig``, resolved and checked.
        """
        return cls(**{f.name: getattr(fields, f.name) for f in dataclasses.fields(fields)})

    @classmethod
    def from_dict(cls, fields, where: str = "config") -> ExperimentConfig:
        """The config a file holds, as a JSON object of every field (``hidden`` a list),
        checked field by field, then as every config is when made.

        Args:
          fields: the parsed JSON object (``dataclasses.asdict`` of a config, as saved).
          where: what holds it, for the messages (``"policy.msgpack: its config"``).

        Returns:
          The config, resolved. InputError, naming ``where`` and the field, for a value that
          is not an object, a missing or unknown field (the allowed ones listed), a value of
          the wrong type or out of range.
        """
        names = [f.name for f in dataclasses.fields(cls)]
        if not isinstance(fields, dict):
            raise InputError(
                f"{where} must be a JSON object of the config's fields, got {type(fields).__name__}"
            )
        unknown = sorted(map(str, set(fields) - set(names)))
        if unknown:
            raise InputError(
                f"{where} has unknown field(s) {', '.join(map(repr, unknown))}; the allowed "
                f"fields are {', '.join(names)}"
            )
        missing = [n for n in names if n not in fields]
        if missing:
            raise InputError(f"{where} lacks the field(s) {', '.join(map(repr, missing))}")
        hints = typing.get_type_hints(cls)
        values = {}
        for name in names:
            values[name] = _json_field(f"{where}: {name}", fields[name], hints[name])
        try:
            return cls(**values)
        except InputError as err:
            raise InputError(f"{where}: {err}") from None

    @property
    def biris(self) -> BirisSettings:
        """The BIRIS settings the actor loss reads."""
        return BirisSettings(
            self.biris_alpha, self.biris_beta, self.biris_clip, self.biris_space, self.biris_sigma
        )

    @property
    def name(self) -> str:
        """``sac``, ``sac+per``, ``td3+biris``, ... (``+biris`` when biris_alpha > 0)."""
        parts = [self.algo] + (["per"] if self.replay == "per" else [])
        return "+".join(parts + (["biris"] if self.biris_alpha > 0 else []))

    def agent_key(self) -> ExperimentConfig:
        """The config with every field the agent's computation does not read reset to its default.

        Runs with equal keys share compiled programs.

        Returns:
          The key, an ``ExperimentConfig``.
        """
        loop_only = (
            "replay",
            "env",
            "steps",
            "seeds",
            "seed",
            "batch_size",
            "buffer_size",
            "warmup",
            "per_alpha",
            "per_beta",
            "per_beta_final",
            "per_eps",
            "eval_every",
            "eval_episodes",
            "reuse_states",
            "checkpoint_every",
        )
        defaults = {f.name: f.default for f in dataclasses.fields(self) if f.name in loop_only}
        return dataclasses.replace(self, **defaults)


def _check_fields(c: ExperimentConfig) -> None:
    """Check every field of a config whose defaults are filled in (``InputError`` naming
    the first bad one)."""
    if not isinstance(c.env, str) or not c.env:
        raise InputError(f"env must be a Gymnasium task id (a non-empty str), got {c.env!r}")
    if c.replay not in ("uniform", "per"):
        raise InputError(f"replay must be one of 'uniform', 'per', got {c.replay!r}")
    if c.biris_space not in BIRIS_SPACES:
        raise InputError(
            f"biris_space must be one of {', '.join(map(repr, BIRIS_SPACES))}, "
            f"got {c.biris_space!r}"
        )
    check_real("biris_alpha", c.biris_alpha, low=0.0, high=F32_MAX)
    check_real("biris_beta", c.biris_beta, high=0.0)
    check_real("biris_sigma", c.biris_sigma, low=0.0, low_open=True)
    check_int("steps", c.steps, minimum=1)
    check_int("seeds", c.seeds, minimum=1)
    check_int("seed", c.seed, minimum=0)
    check_hidden(c.hidden)
    check_int("batch_size", c.batch_size, minimum=1)
    check_int("buffer_size", c.buffer_size, minimum=1)
    check_int("warmup", c.warmup, minimum=0)
    check_real("gamma", c.gamma, low=0.0, high=1.0)
    check_real("tau", c.tau, low=0.0, high=1.0, low_open=True)
    for name in ("actor_lr", "critic_lr", "alpha_lr"):
        check_real(name, getattr(c, name), low=0.0, low_open=True, high=MAX_LR)
    check_real("per_eps", c.per_eps, low=0.0, low_open=True)
    check_real("entropy_coef", c.entropy_coef, low=0.0, low_open=c.auto_entropy)
    check_real("exploration_noise", c.exploration_noise, low=0.0)
    check_real("policy_noise", c.policy_noise, low=0.0)
    check_real("noise_clip", c.noise_clip, low=0.0)
    check_int("actor_delay", c.actor_delay, minimum=1)
    check_real("per_alpha", c.per_alpha, low=0.0)
    check_real("per_beta", c.per_beta, low=0.0, high=1.0)
    check_real("per_beta_final", c.per_beta_final, low=0.0, high=1.0)
    check_int("eval_every", c.eval_every, minimum=1)
    check_int("eval_episodes", c.eval_episodes, minimum=1)
    check_int("reuse_states", c.reuse_states, minimum=1)
    if c.checkpoint_every is not None:
        check_int("checkpoint_every", c.checkpoint_every, minimum=1)
    filled = min(c.warmup, c.buffer_size, c.steps)
    if c.batch_size > filled:
        raise InputError(
            f"batch_size must be <= the transitions stored when learning starts "
            f"(min(warmup, buffer_size, steps) = {filled}), got {c.batch_size}"
        )
    check_counts(c)


def make_config(algo: str, replay: str = "uniform", biris_alpha: float = 0.0, **fields):
    """The config of one {sac, td3} x {uniform, per} x {BIRIS alpha or off} combination.

    Args:
      algo: ``"sac"`` or ``"td3"``.
      replay: ``"uniform"`` or ``"per"``.
      biris_alpha: the BIRIS weight (0: off).
      **fields: any other ``ExperimentConfig`` field.

    Returns:
      The ``ExperimentConfig``, resolved and checked in full.
      InputError for an unknown field (the allowed ones listed) or algorithm.
    """
    names = [f.name for f in dataclasses.fields(ExperimentConfig)]
    unknown = sorted(set(fields) - set(names))
    if unknown:
        raise InputError(
            f"unknown config field(s) {', '.join(map(repr, unknown))}; the allowed fields are "
            f"{', '.join(names)}"
        )
    for name, value, allowed in (
        ("algo", algo, ("sac", "td3")),
        ("replay", replay, ("uniform", "per")),
    ):
        if value not in allowed:
            raise InputError(
                f"{name} must be one of {', '.join(map(repr, allowed))}, got {value!r}"
            )
    return ExperimentConfig(algo=algo, replay=replay, biris_alpha=biris_alpha, **fields)


def table2_configs(biris_alpha: float = DEFAULT_BIRIS_ALPHA, **fields) -> list[ExperimentConfig]:
    """Table 2's six rows: SAC, SAC+PER, SAC+BIRIS, TD3, TD3+PER, TD3+BIRIS.

    Args:
      biris_alpha: the alpha of the +BIRIS rows.
      **fields: any other ``ExperimentConfig`` field, for every row.

    Returns:
      The six configs, in Table 2's order.
    """
    rows = []
    for algo in ("sac", "td3"):
        rows.append(make_config(algo, "uniform", 0.0, **fields))
        rows.append(make_config(algo, "per", 0.0, **fields))
        rows.append(make_config(algo, "uniform", biris_alpha, **fields))
    return rows


def all_combinations(biris_alpha: float = DEFAULT_BIRIS_ALPHA, **fields):
    """All eight {sac, td3} x {uniform, per} x {off, BIRIS} configs.

    Args:
      biris_alpha: the alpha of the BIRIS configs.
      **fields: any other ``ExperimentConfig`` field, for every config.

    Returns:
      The eight configs.
    """
    return [
        make_config(a, r, b, **fields)
        for a in ("sac", "td3")
        for r in ("uniform", "per")
        for b in (0.0, biris_alpha)
    ]


def check_config(name: str, cfg) -> None:
    """Check that ``cfg`` is an ``ExperimentConfig``.

    Args:
      name: the argument's name, for the error.
      cfg: the value to check.

    Raises:
      InputError: naming ``name`` when ``cfg`` is anything else.
    """
    if not isinstance(cfg, ExperimentConfig):
        raise InputError(
            f"{name} must be a biris.agents.ExperimentConfig (e.g. make_config('sac', ...)), "
            f"got {type(cfg).__name__}"
        )
