"""A MiniGrid cell's plain data, without JAX: its methods, the one check of its
arguments, and its result.

A *cell* is (task, buffer size m, a list of methods, a list of seeds); ``run_cell`` in
``biris.gridworld.harness`` trains it. ``check_cell`` is the one validation of a cell's
arguments: the harness, the ``minigrid`` job kind and the commands all call it, so bad
input fails the same way everywhere, before any work.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from biris._checks import F32_MAX, MAX_LR, check_int, check_real
from biris.errors import InputError
from biris.gridworld.mdp import GridMDP, build_mdp
from biris.gridworld.methods import get_family
from biris.theory.bounds import theorem4_bound

Init = Literal["torch", "flax"]
"""The CNN's initialisation: PyTorch's default (the paper's) or flax's."""
INITS: tuple[str, ...] = ("torch", "flax")
"""The values of ``Init``."""

Estimator = Literal["is", "wis"]
"""The estimator a method trains and is judged with: ``"is"`` or ``"wis"``."""
ESTIMATORS: tuple[str, ...] = ("is", "wis")
"""The values of ``Estimator``."""
SAMPLERS: tuple[str, ...] = ("tables", "env")
"""Where buffers are sampled from: the enumerated ``"tables"`` or the real gymnasium ``"env"``."""


@dataclass(frozen=True)
class Method:
    """One training recipe: a registered family (its objective and split), the estimator,
    the family's coefficient, Adam's learning rate and the number of gradient steps.

    Attributes:
        name: the method's label in results (e.g. ``"PG+WIS+BIRIS"``).
        estimator: ``"is"`` or ``"wis"``: the estimate it trains on and is judged by.
        coef: the family's coefficient (BIRIS's alpha, PPO's eps, ...).
        lr: Adam's learning rate.
        steps: full-batch gradient steps.
        family: a name registered in ``biris.gridworld.methods`` (default ``"biris"``).
    """

    name: str
    estimator: Estimator = "is"
    coef: float = 0.0
    lr: float = 1e-4
    steps: int = 20
    family: str = "biris"

    def __post_init__(self):
        if self.estimator not in ESTIMATORS:
            raise InputError(f"estimator must be one of {ESTIMATORS}, got {self.estimator!r}")
        object.__setattr__(self, "coef", get_family(self.family).check_coef(self.coef))
        check_real("lr", self.lr, low=0.0, high=MAX_LR)
        check_int("steps", self.steps, minimum=0)

    @property
    def alpha(self) -> float:
        """The BIRIS weight: the coefficient of the ``biris`` family, else 0."""
        return self.coef if self.family == "biris" else 0.0

    @property
    def split(self) -> str:
        """Which data trains and which judges (see ``biris.gridworld.methods.Family``)."""
        return get_family(self.family).split

    @classmethod
    def from_spec(cls, spec: str, estimator: str, lr: float, steps: int) -> Method:
        """The method a spec names: ``"family"`` or ``"family:coef"``, e.g. ``"ppo-clip:0.2"``.

        Args:
            spec: a registered family's name, optionally with its coefficient after ``:``.
            estimator: ``"is"`` or ``"wis"``.
            lr: Adam's learning rate.
            steps: full-batch gradient steps.

        Returns:
            The method, named by the family's label (e.g. ``"WIS+PPO-clip eps=0.2"``).

        Raises:
            InputError: an unknown family, a coefficient that is not a number or is out of
                the family's range.
        """
        if not isinstance(spec, str):
            raise InputError(f"a method spec must be a string 'family[:coef]', got {spec!r}")
        name, _, text = spec.partition(":")
        family = get_family(name)
        try:
            coef = float(text) if text else 0.0
        except ValueError:
            raise InputError(
                f"method spec {spec!r}: the coefficient {text!r} is not a number"
            ) from None
        coef = family.check_coef(coef)
        label = family.label.format(E=estimator.upper(), coef=coef)
        return cls(label, estimator, coef, lr, steps, family=name)


def paper_methods(alpha: float = 0.1, lr: float = 1e-4, steps: int = 20) -> tuple[Method, ...]:
    """PG+IS, PG+WIS, PG+IS+BIRIS, PG+WIS+BIRIS with the paper's code defaults.

    The four rows of Table 1; the defaults (alpha 0.1, Adam lr 1e-4, 20 full-batch steps)
    are those of the public MiniGrid script, ``MiniGrid/main.py`` of yingchengyang/BIRIS.

    Args:
      alpha: the BIRIS weight of the +BIRIS methods, >= 0.
      lr: Adam's learning rate.
      steps: full-batch gradient steps on the buffer.

    Returns:
      The four ``Method`` objects, in Table 1's order.
    """
    check_real("alpha", alpha, low=0.0, high=F32_MAX)
    return (
        Method("PG+IS", "is", 0.0, lr, steps),
        Method("PG+WIS", "wis", 0.0, lr, steps),
        Method("PG+IS+BIRIS", "is", alpha, lr, steps),
        Method("PG+WIS+BIRIS", "wis", alpha, lr, steps),
    )


@dataclass
class CellResult:
    """Per-run records of one cell; arrays are (n_methods, n_seeds) unless noted."""

    task: str
    m: int
    seeds: tuple[int, ...]
    methods: tuple[Method, ...]
    delta: float
    j: np.ndarray  # exact J of the trained policy
    j_hat: np.ndarray  # J_hat on the training buffer with the method's own estimator
    j_hat_is: np.ndarray  # ... with IS (Theorem 4 is stated for IS)
    j_hat_wis: np.ndarray
    p_goal: np.ndarray
    eps1: np.ndarray  # exact KL[p^pi || p^pi_hat]
    eps2: np.ndarray  # L(pi, B) = mean_i |1 - w_i|
    ess: np.ndarray  # effective sample size of the buffer weights
    j_behavior: np.ndarray  # (n_seeds,) exact J(pi_hat)
    buffer_return: np.ndarray  # (n_seeds,) mean return in the buffer
    bound: np.ndarray = field(init=False)
    bound_held: np.ndarray = field(init=False)

    def __post_init__(self):
        eps1 = np.where(np.isfinite(self.eps1), self.eps1, np.inf)
        bound = np.full(self.j.shape, np.inf)
        for idx in np.ndindex(self.j.shape):
            if np.isfinite(eps1[idx]) and np.isfinite(self.eps2[idx]):
                bound[idx] = theorem4_bound(
                    self.m, float(max(eps1[idx], 0.0)), float(self.eps2[idx]), self.delta
                )
        self.bound = bound
        self.bound_held = np.abs(self.j_hat_is - self.j) <= bound

    @property
    def reuse_error(self) -> np.ndarray:
        """``j_hat - j``: the reuse error of every run (Definition 1), (n_methods, n_seeds)."""
        return self.j_hat - self.j

    @property
    def improvement(self) -> np.ndarray:
        """True improvement J(trained) - J(pi_hat), per method and seed."""
        return self.j - self.j_behavior[None, :]

    def method_index(self, name: str) -> int:
        """The row of method ``name`` in the cell's arrays.

        Args:
          name: a method's name, e.g. ``"PG+IS"``.

        Returns:
          Its index in ``methods``.

        Raises:
          KeyError: when the cell has no such method (the message lists them).
        """
        names = [m.name for m in self.methods]
        if name not in names:
            raise KeyError(f"no method {name!r} in this cell; methods: {names}")
        return names.index(name)


def task_mdp(task: str, layout_seed: int | None = None) -> GridMDP:
    """The task's MDP; with ``layout_seed``, the one layout of ``reset(seed=layout_seed)``.

    A fixed layout makes tasks whose grid or start is random per reset (e.g. FourRooms)
    enumerable; a task with a fixed grid and start (e.g. DistShift1) needs none.

    Args:
      task: a MiniGrid task id.
      layout_seed: the reset seed whose layout and start are used (None: the task's own).

    Returns:
      The ``GridMDP`` (built once, then cached).
    """
    if layout_seed is None:
        return build_mdp(task)
    return build_mdp(task, check_int("layout_seed", layout_seed, minimum=0), fixed_seed=True)


def sweep_methods(
    estimators, alphas, step_counts, lrs, base_lr, base_steps, remedies=()
) -> list[Method]:
    """The trade-off's recipes: BIRIS over alpha, the simpler remedies without it (fewer
    steps, a smaller lr), and any registered families named by ``remedies``.

    Args:
        estimators: ``"is"`` and/or ``"wis"``; every recipe is made for each.
        alphas: BIRIS weights (0: plain PG at the base lr and steps).
        step_counts: gradient-step counts of plain PG at the base lr.
        lrs: learning rates of plain PG at the base steps.
        base_lr: Adam's learning rate of every other recipe.
        base_steps: the gradient steps of every other recipe.
        remedies: method specs ``"family[:coef]"`` (see ``Method.from_spec``).

    Returns:
        The methods, per estimator in the order above.

    Raises:
        InputError: a bad spec or coefficient, or two recipes of one name.
    """
    methods = []
    for e in estimators:
        tag = e.upper()
        for a in alphas:
            methods.append(Method.from_spec(f"biris:{float(a)!r}", e, base_lr, base_steps))
        for n in step_counts:
            methods.append(Method(f"{tag} steps={n}", e, 0.0, base_lr, n))
        for lr in lrs:
            methods.append(Method(f"{tag} lr={lr:g}", e, 0.0, lr, base_steps))
        for spec in remedies:
            methods.append(Method.from_spec(spec, e, base_lr, base_steps))
    names = [mt.name for mt in methods]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise InputError(f"two recipes are named {twice[0]!r}: give each setting once")
    return methods


def check_tasks(tasks, layout_seed: int | None = None) -> tuple[str, ...]:
    """Unknown or non-enumerable tasks fail here, before any training starts.

    Args:
      tasks: MiniGrid task ids.
      layout_seed: as in ``task_mdp``.

    Returns:
      The tasks, as a tuple.
    """
    tasks = tuple(tasks)
    if not tasks:
        raise InputError("tasks must list at least one task")
    for t in tasks:
        # InputError naming the supported ids, or why it cannot be enumerated (a random
        # layout or start: with both ways to fix it, layout_seed and --layout-seed)
        task_mdp(t, layout_seed)
    return tasks


def check_seeds(seeds) -> tuple[int, ...]:
    """Check a list of seeds: at least one, each an int in [0, 2**31).

    Args:
      seeds: the seeds.

    Returns:
      The seeds, as a tuple of ints.
    """
    seeds = tuple(check_int("seed", s, minimum=0) for s in seeds)
    if not seeds:
        raise InputError("seeds must list at least one seed")
    if max(seeds) >= 2**31:
        raise InputError(f"seeds must be < 2**31, got {max(seeds)}")
    return seeds


def check_cell(
    task: str | None,
    m: int,
    seeds: Sequence[int],
    methods: Sequence[Method],
    *,
    init: str = "torch",
    sampler: str = "tables",
    delta: float = 0.05,
    checkpoints: Sequence[int] | None = None,
    layout_seed: int | None = None,
) -> dict:
    """Every argument of a cell checked, before any work.

    Args:
      task: the task id (None: not checked, e.g. when a prepared cell already holds it).
      m: the buffer size (>= 2).
      seeds: the seeds.
      methods: the ``Method`` objects (distinct names).
      init: ``"torch"`` or ``"flax"``.
      sampler: ``"tables"`` or ``"env"``.
      delta: Theorem 4's failure probability, in (0, 1).
      checkpoints: optional increasing step counts.
      layout_seed: as in ``task_mdp``.

    Returns:
      The arguments normalised (tuples, ints, floats), by name.
    """
    m = check_int("m", m, minimum=2)
    seeds = check_seeds(seeds)
    methods = tuple(methods)
    if not methods:
        raise InputError("methods must list at least one method")
    if init not in INITS:
        raise InputError(f"init must be one of {INITS}, got {init!r}")
    if sampler not in SAMPLERS:
        raise InputError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
    delta = check_real("delta", delta, low=0.0, high=1.0, low_open=True, high_open=True)
    if checkpoints is not None:
        checkpoints = tuple(check_int("checkpoint", c, minimum=0) for c in checkpoints)
        if not checkpoints or list(checkpoints) != sorted(set(checkpoints)):
            raise InputError(f"checkpoints must be increasing step counts, got {list(checkpoints)}")
    if task is not None:
        check_tasks([task], layout_seed)
    return dict(
        m=m,
        seeds=seeds,
        methods=methods,
        init=init,
        sampler=sampler,
        delta=delta,
        checkpoints=checkpoints,
    )
