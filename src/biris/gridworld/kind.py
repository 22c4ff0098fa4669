"""The job kind of the MiniGrid harness: one (task, m) cell of Table 1 for a seed group.

Its variants are the methods (PG+IS, PG+WIS, PG+IS+BIRIS, PG+WIS+BIRIS, or the
trade-off's recipes); each run stores the metrics of ``MINIGRID_METRICS``. The harness
(JAX) is imported inside ``run``, so that a sweep that only reads its file does not pay
for it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from biris._checks import check_fits, check_int
from biris.errors import InputError
from biris.experiments.kinds import JobResult, Kind
from biris.gridworld.cell import check_cell, paper_methods, sweep_methods, task_mdp


@dataclass(frozen=True)
class MinigridParams:
    """The parameters of a ``minigrid`` job: one (task, m) MiniGrid cell.

    ``recipe`` picks the methods: ``paper`` (the methods named in ``methods``, at ``alpha``,
    ``lr``, ``steps``) or ``tradeoff`` (``biris.gridworld.cell.sweep_methods``).
    """

    task: str = "MiniGrid-Empty-5x5-v0"
    m: int = 30
    recipe: str = "paper"
    """paper: the methods named in ``methods``; tradeoff: BIRIS over ``alphas`` and the
    remedies without it (``step_counts`` fewer steps, ``lrs`` smaller lr), both estimators."""
    methods: tuple[str, ...] = ("PG+IS", "PG+WIS", "PG+IS+BIRIS", "PG+WIS+BIRIS")
    alpha: float = 0.1
    lr: float = 1e-4
    steps: int = 20
    alphas: tuple[float, ...] = (0.0, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0)
    step_counts: tuple[int, ...] = (1, 2, 5, 10)
    lrs: tuple[float, ...] = (1e-5, 2e-5, 5e-5)
    remedies: tuple[str, ...] = ()
    """tradeoff recipe only: further recipes as method specs ``"family[:coef]"`` of the
    families registered in ``biris.gridworld.methods`` (e.g. ``"ppo-clip:0.2"``)."""
    init: str = "torch"
    sampler: str = "tables"
    delta: float = 0.05
    layout_seed: int | None = None
    checkpoints: tuple[int, ...] | None = None
    """paper recipe only: evaluate the same training runs after each of these step counts
    (the methods' ``steps`` are then ignored); variants are named ``method@steps``."""


RECIPES = ("paper", "tradeoff")
"""The values of ``MinigridParams.recipe``."""
# parameters a recipe does not read: left out of its jobs (and so of their ids)
_UNUSED = {
    "paper": ("alphas", "step_counts", "lrs", "remedies"),
    "tradeoff": ("methods", "alpha"),
}


MINIGRID_METRICS = (
    "j",
    "j_hat",
    "j_hat_is",
    "j_hat_wis",
    "p_goal",
    "eps1",
    "eps2",
    "ess",
    "bound",
    "bound_held",
    "j_behavior",
    "buffer_return",
)
"""The per-run metrics a ``minigrid`` job stores: J, J_hat (own estimator, IS, WIS), Theorem 4's
terms, the behaviour policy's return, and more.
"""


class MinigridKind(Kind):
    """The kind ``minigrid``: one (task, m) cell of the MiniGrid harness for a seed group.

    Its variants are the methods (``PG+IS``, ..., or the trade-off's recipes).
    """

    name = "minigrid"
    hashed_name = "table1"  # its former name, in the ids of every job stored under it
    # 2: the BIRIS penalty acts on every log-weight (no snap of small ones to 0), with
    # the gradient 0 at w = 1
    version = "2"
    params = MinigridParams
    default_workers = 1  # a job uses every core through XLA already

    def normalise(self, params: dict) -> dict:
        """The ``MinigridParams`` of a job, checked with ``check_cell``; unused fields left out.

        Args:
          params: the job's parameters, as a sweep file gives them.

        Returns:
          The parameters with the defaults filled in, every value checked (JSON-able).
        """
        listed = ("methods", "alphas", "step_counts", "lrs", "remedies", "checkpoints")
        tuples = {k: tuple(params[k]) for k in listed if params.get(k) is not None}
        p = MinigridParams(**{**params, **tuples})
        if p.recipe not in RECIPES:
            raise InputError(f"recipe must be one of {RECIPES}, got {p.recipe!r}")
        known = [mt.name for mt in paper_methods()]
        if p.recipe == "paper" and (not p.methods or any(m not in known for m in p.methods)):
            raise InputError(f"methods must be a non-empty subset of {known}, got {p.methods}")
        if p.checkpoints is not None:
            if p.recipe != "paper":
                raise InputError("checkpoints go with recipe = 'paper'")
            for c in p.checkpoints:
                check_int("checkpoint", c, minimum=1)
        d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(p).items()}
        unused = _UNUSED[p.recipe] + (("checkpoints",) if p.checkpoints is None else ())
        for k in unused + (("remedies",) if not p.remedies and "remedies" in d else ()):
            d.pop(k, None)
        # the one check of a cell's arguments, as run_cell makes it (the methods check
        # their alpha, lr and steps)
        check_cell(
            p.task,
            p.m,
            (0,),
            self.methods(d),
            init=p.init,
            sampler=p.sampler,
            delta=p.delta,
            checkpoints=p.checkpoints,
            layout_seed=p.layout_seed,
        )
        _check_buffer_memory(p)
        return d

    def label(self, params: dict) -> str:
        """``"<task> m=<m>"``.

        Args:
          params: the job's normalised parameters.

        Returns:
          The label.
        """
        return f"{params['task']} m={params['m']}"

    def methods(self, params: dict):
        """The ``Method`` objects of a job's recipe.

        Args:
          params: the job's normalised parameters.

        Returns:
          The methods, in the order of their variants.
        """
        if params.get("recipe", "paper") == "tradeoff":
            alphas = tuple(params["alphas"])
            alphas = alphas if 0.0 in alphas else (0.0, *alphas)  # the base recipe anchors both
            return tuple(
                sweep_methods(
                    ("is", "wis"),
                    alphas,
                    params["step_counts"],
                    params["lrs"],
                    params["lr"],
                    params["steps"],
                    params.get("remedies", ()),
                )
            )
        all_ = paper_methods(alpha=params["alpha"], lr=params["lr"], steps=params["steps"])
        return tuple(mt for mt in all_ if mt.name in params["methods"])

    def run(self, params, seeds, context) -> JobResult:
        """Run the cell (``biris.gridworld.harness.run_cell``) and store each run's metrics.

        Args:
          params: the job's normalised parameters.
          seeds: the job's seed group.
          context: where it may keep a checkpoint, and its progress callback.

        Returns:
          The ``JobResult``.
        """
        from biris.gridworld.harness import run_cell

        context.report(0.0, f"{self.label(params)}, seeds {seeds[0]}..{seeds[-1]}")
        cks = params.get("checkpoints")
        cells = run_cell(
            params["task"],
            params["m"],
            seeds,
            self.methods(params),
            init=params["init"],
            sampler=params["sampler"],
            delta=params["delta"],
            layout_seed=params["layout_seed"],
            checkpoints=cks,
        )
        out = JobResult()
        for n, cell in zip([None] if cks is None else cks, [cells] if cks is None else cells):
            for i, mt in enumerate(cell.methods):
                variant = mt.name if n is None else f"{mt.name}@{n}"
                for k, seed in enumerate(cell.seeds):
                    for name in MINIGRID_METRICS:
                        arr = getattr(cell, name)
                        v = arr[k] if arr.ndim == 1 else arr[i, k]
                        out.metrics.append((variant, seed, name, float(v)))
        return out


def _check_buffer_memory(p: MinigridParams) -> None:
    """A buffer of ``m`` trajectories of one seed must fit in memory: sampled, each is the
    uniform draws of its steps (float32) and its state-action visit counts (float32, one
    per state-action pair), with room for the copies the gradient steps make."""
    mdp = task_mdp(p.task, p.layout_seed)
    per_trajectory = 2 * (12 * (mdp.max_steps + 1) + 8 * (mdp.n_states * mdp.n_actions + 1))
    check_fits("m", p.m, per_trajectory, f"the buffer of one seed on {p.task}")
