"""The plugin API of the experiments a sweep can run: one ``Kind`` each, with typed
parameters, and the one way a job is run (``execute``).

A kind turns a parameter dict and a seed group into a ``JobResult``: per-run metrics
(``variant``, ``seed``, ``name``, ``value``) and curves (the same plus ``step``). Its
``version`` enters every job id: bump it when a change alters the numbers a job gives,
and the store re-runs those jobs instead of mixing old and new results.

The built-in kinds live beside their domain and are found by name (``KINDS``):

- ``minigrid``: one (task, m) cell of Table 1 for a seed group (the MiniGrid harness;
  ``biris.gridworld.kind``); variants are the methods PG+IS, PG+WIS, PG+IS+BIRIS,
  PG+WIS+BIRIS. Its former name ``table1`` still names it (``RENAMED``), and its job
  ids hash that name, so stored jobs keep their ids.
- ``mujoco``: one ``ExperimentConfig`` (SAC/TD3 x replay x BIRIS) for a seed group
  (``biris.agents.kind``).
- ``synthetic``: deterministic numbers with an optional sleep, no JAX: checks a backend
  or a cluster (and the store's kill safety) in seconds (this module).

A kind's module is imported on first use of its name, so this package imports none of
the domains; heavy modules (JAX, MuJoCo) are imported inside ``run`` so that a worker, or
a sweep that only reads its file, does not pay for them.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from biris._checks import check_fits, check_int, check_real
from biris.errors import InputError

Progress = Callable[[float, str], None]  # (fraction done, message)
"""A progress callback: ``progress(fraction done, message)``."""


@dataclass
class JobResult:
    """What a job hands back to the runner, which writes it to the store in one go.

    - ``metrics``: per-run rows ``(variant, seed, name, value)``;
    - ``curves``: per-run rows ``(variant, seed, name, step, value)``;
    - ``info``: JSON-able facts of the job (``wall_s``, ...), stored with it;
    - ``events``: what happened in the job that its line in the progress display names
      when it ends, each a dict ``{"event": name, "text": one line}`` (more keys may hold
      data), e.g. ``{"event": "diverged", "text": "seed 3: actor loss became nan ..."}``.
      The line reads ``done, diverged (TEXT; TEXT)``, events of one name together.
      Events are shown, not stored: what is to be kept goes into ``info`` as well.
    """

    metrics: list[tuple[str, int, str, float]] = field(default_factory=list)
    curves: list[tuple[str, int, str, int, float]] = field(default_factory=list)
    info: dict = field(default_factory=dict)
    events: list[dict] = field(default_factory=list)


class Kind:
    """What a job runs. A kind of one's own subclasses this and sets:

    - ``name`` and ``version`` (bump the version when a change alters the numbers a job
      gives: it enters every job id, so the store re-runs those jobs);
    - ``params``: a dataclass whose fields are the parameters, with their defaults;
    - ``normalise(params) -> dict``: the defaults filled in and every value checked
      (raise ``ValueError`` naming the field): called for every job before any runs;
    - ``run(params, seeds, context) -> JobResult``: the job's metrics and curves;
      ``context.report(fraction, message)`` shows progress, ``context.checkpoint_dir``
      (or None) is where it may keep a checkpoint;
    - optionally ``default_workers`` (jobs a local sweep runs at once unless told: None
      for one per core, 1 for jobs that use every core already),
      ``keeps_checkpoint(params)`` (whether a job is given a checkpoint folder),
      ``rate_basis(params)`` (how ``--dry-run`` scales a measured speed to a job) and
      ``hashed_name`` (the name that enters job ids, where not the one the sweep gives:
      a kind renamed, or moved to another module, names its former name there, and its
      stored jobs keep their ids).

    A sweep names it by its dotted path, ``kind = "mypkg.kinds:MyKind"``.
    """

    name: str = ""
    hashed_name: str = ""  # "": the name the sweep gives (a built-in name, or the path)
    version: str = "1"
    params: type  # a dataclass whose fields are the parameters, with their defaults
    exclude: tuple[str, ...] = ()
    default_workers: int | None = None

    def param_names(self) -> list[str]:
        """The parameters a job of this kind holds: the fields of ``params``, less ``exclude``.

        Returns:
          Their names.
        """
        return [f.name for f in dataclasses.fields(self.params) if f.name not in self.exclude]

    def normalise(self, params: dict) -> dict:
        """Defaults filled in and every value checked (ValueError naming the field).

        Called for every job of a sweep before any runs.

        Args:
          params: the job's parameters, as a sweep file gives them.

        Returns:
          The parameters with the defaults filled in, every value checked (JSON-able).
        """
        raise NotImplementedError

    def label(self, params: dict) -> str:
        """A job's label in the store, the progress line and the report (default: the kind's name).

        Args:
          params: the job's normalised parameters.

        Returns:
          The label.
        """
        return self.name

    def check_seeds(self, seeds: Sequence[int]) -> None:
        """Check a job's seed group (default: each an int >= 0).

        Args:
          seeds: the seed group.
        """
        for s in seeds:
            check_int("seed", s, minimum=0)

    def keeps_checkpoint(self, params: dict) -> bool:
        """Whether a job keeps a checkpoint (default: no).

        The runner then gives it a folder of its own, ROOT/<job_id>, as
        ``context.checkpoint_dir``, and clears the folder once the job is recorded.

        Args:
          params: the job's normalised parameters.

        Returns:
          True to be given the folder.
        """
        return False

    def rate_basis(self, params: dict) -> RateBasis | None:
        """How a job's time follows from measured speeds (default: None, the median wall
        time of done jobs of the same label and seed-group size).

        Args:
          params: the job's normalised parameters.

        Returns:
          A ``RateBasis`` for a job that runs a count of steps at a speed that carries over
          from like jobs, or None.
        """
        return None

    def run(self, params: dict, seeds: tuple[int, ...], context: JobContext) -> JobResult:
        """Run one job: its metrics and curves.

        ``context.report(fraction, message)`` shows progress; ``context.checkpoint_dir`` (or
        None) is where it may keep a checkpoint.

        Args:
          params: the job's normalised parameters.
          seeds: the job's seed group.
          context: where it may keep a checkpoint, and its progress callback.

        Returns:
          The ``JobResult``.
        """
        raise NotImplementedError


class RateBasis(NamedTuple):
    """How ``biris sweep --dry-run`` estimates a job of a kind that runs steps at a speed.

    Attributes:
      steps: the steps the job runs (its time: steps over the measured steps/s).
      like: what must match for a done job's steps/s to carry over (e.g. network widths).
      near: what makes a done job nearer (e.g. its task): the speeds of those alone are
        taken where any is done.
    """

    steps: float
    like: tuple
    near: object = None


@dataclass
class JobContext:
    """Where a job may keep a checkpoint, and how it reports progress."""

    checkpoint_dir: str | None = None
    progress: Progress | None = None

    def report(self, fraction: float, message: str = "") -> None:
        """Report progress, if a callback was given.

        Args:
          fraction: the share of the job done, in [0, 1].
          message: a short status.
        """
        if self.progress is not None:
            self.progress(fraction, message)


# ---- synthetic ---------------------------------------------------------------------


@dataclass(frozen=True)
class SyntheticParams:
    """The parameters of a ``synthetic`` job."""

    mean: float = 0.0
    """Centre of the numbers drawn."""
    n_metrics: int = 3
    curve_points: int = 20
    sleep_s: float = 0.0
    """Seconds each job sleeps (spread over its curve points)."""
    fail: bool = False
    """Raise an error instead of returning (to see a failed job recorded)."""


ROW_BYTES = 300
"""Memory of one metric or curve row of a job's result, about: its tuple in the worker, the
pickled copy the runner receives and the store's insert."""


class SyntheticKind(Kind):
    """The kind ``synthetic``: deterministic numbers with an optional sleep, no JAX.

    It checks a backend or a cluster (and the store's kill safety) in seconds.
    """

    name = "synthetic"
    version = "1"
    params = SyntheticParams

    def normalise(self, params: dict) -> dict:
        """The ``SyntheticParams`` of a job, checked.

        Args:
          params: the job's parameters, as a sweep file gives them.

        Returns:
          The parameters with the defaults filled in, every value checked (JSON-able).
        """
        p = SyntheticParams(**params)
        check_real("mean", p.mean)
        for name in ("n_metrics", "curve_points"):  # rows of a seed, held until the job ends
            check_fits(
                name,
                check_int(name, getattr(p, name), minimum=0),
                ROW_BYTES,
                "the rows of one seed",
            )
        check_real("sleep_s", p.sleep_s, low=0.0)
        if not isinstance(p.fail, bool):
            raise InputError(f"fail must be true or false, got {p.fail!r}")
        return dataclasses.asdict(p)

    def label(self, params: dict) -> str:
        """``"synthetic mean=<mean>"``.

        Args:
          params: the job's normalised parameters.

        Returns:
          The label.
        """
        return f"synthetic mean={params['mean']:g}"

    def run(self, params, seeds, context) -> JobResult:
        """Sleep, then draw the numbers from the seeds.

        Args:
          params: the job's normalised parameters.
          seeds: the job's seed group.
          context: where it may keep a checkpoint, and its progress callback.

        Returns:
          The ``JobResult``.
        """
        if params["fail"]:
            raise RuntimeError(f"synthetic failure (fail = true), seeds {list(seeds)}")
        out = JobResult()
        n = params["curve_points"]
        for seed in seeds:
            rng = np.random.default_rng([seed, int(abs(params["mean"]) * 1000) % 2**31])
            for i in range(params["n_metrics"]):
                out.metrics.append(("x", seed, f"m{i}", float(params["mean"] + rng.normal())))
            for step in range(n):
                out.curves.append(("x", seed, "y", step, float(rng.normal())))
        steps = max(n, 1)
        for i in range(steps):
            time.sleep(params["sleep_s"] / steps)
            context.report((i + 1) / steps, "synthetic")
        return out


KINDS: dict[str, str] = {
    "minigrid": "biris.gridworld.kind:MinigridKind",
    "mujoco": "biris.agents.kind:MujocoKind",
    "synthetic": "biris.experiments.kinds:SyntheticKind",
}
"""The built-in kinds by name: the ``"module:Class"`` path of each, imported on first use."""
RENAMED: dict[str, str] = {"table1": "minigrid"}
"""Former names of built-in kinds -> their names now: sweep files and stores that give a
former name still work (a renamed kind hashes its former name, so job ids stay)."""


def current_name(name):
    """The name of a kind now: a former name of a built-in kind gives its current one.

    Args:
      name: a kind's name as a sweep file or a store gives it.

    Returns:
      The current name (any name not in ``RENAMED`` is itself).
    """
    return RENAMED.get(name, name) if isinstance(name, str) else name


def get_kind(name: str) -> Kind:
    """A built-in kind by name, or a user's own by its dotted path ``"module:Class"``.

    A user's kind is a subclass of ``Kind`` in a module that this process (and every
    worker: installed, or on ``PYTHONPATH``) can import. See ``examples/bandit_kind.py``.

    Args:
      name: ``minigrid``, ``mujoco``, ``synthetic`` (or a former name of one, see
        ``RENAMED``) or ``"module:Class"``.

    Returns:
      An instance of the kind.

    Raises:
      InputError: for an unknown name (with the nearest one) or a path that does not import.
    """
    if not isinstance(name, str) or not name:
        raise InputError(f"kind must be a name or 'module:Class', got {name!r}")
    if current_name(name) in KINDS:
        return _kind_class(KINDS[current_name(name)], name)()
    if ":" not in name:
        close = difflib.get_close_matches(name, list(KINDS), n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise InputError(
            f"kind must be one of {sorted(KINDS)} or a dotted path "
            f"'module:Class' to a Kind of your own, got {name!r}{hint}"
        )
    return _kind_class(name, name)()


def _kind_class(path: str, name: str) -> type[Kind]:
    """The ``Kind`` subclass at ``"module:Class"`` (``name``: what the sweep called it)."""
    module, _, attr = path.partition(":")
    try:
        cls = getattr(importlib.import_module(module), attr, None)
    except ImportError as err:
        raise InputError(
            f"kind {name!r}: cannot import module {module!r} ({err}); it must be "
            "installed or on PYTHONPATH"
        ) from None
    if not (isinstance(cls, type) and issubclass(cls, Kind)):
        raise InputError(
            f"kind {name!r}: {module}.{attr} must be a subclass of biris.experiments.kinds.Kind"
        )
    return cls


def execute(job: dict, checkpoint_dir: str | None = None, progress: Progress | None = None):
    """Run one job in this process.

    A top-level function, so process pools and Ray can ship it to a worker.

    Args:
      job: the job in ``Job.to_json()`` form.
      checkpoint_dir: where it may keep a checkpoint, or None.
      progress: its progress callback, or None.

    Returns:
      The ``JobResult``.
    """
    kind = get_kind(job["kind"])
    start = time.perf_counter()
    result = kind.run(job["params"], tuple(job["seeds"]), JobContext(checkpoint_dir, progress))
    result.info.setdefault("wall_s", time.perf_counter() - start)
    return result
