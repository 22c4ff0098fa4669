"""Run a sweep's unfinished jobs on a backend and write each result to the store.

Backends
- ``local``: jobs in this process (``workers = 1``) or in a pool of ``workers`` spawned
  processes; seeds of a job are batched inside it (one vmapped update).
- ``ray``: one Ray task per job on a local Ray instance or the cluster at ``address``,
  as many at once as the cluster holds; Ray retries a task whose worker or node died
  (``retries`` times), and a MuJoCo job resumes from its checkpoint wherever the retry
  lands. Every node needs biris installed.

Whatever the backend, only this process writes the store, one transaction per finished
job, so a sweep killed at any moment and run again ends with exactly the rows of an
uninterrupted run: finished jobs are skipped, the rest run again. A store that
``Store.check`` calls damaged is refused before anything runs.
"""

from __future__ import annotations

import importlib.util
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from biris._locations import check_root
from biris._progress import draw_line, hms, is_terminal
from biris._provenance import git_revision
from biris.errors import InputError
from biris.experiments._interrupt import sigterm_as_interrupt
from biris.experiments._jobs import Claims, checkpoint_dir, clear_checkpoint, error_text
from biris.experiments._pool import run_pool
from biris.experiments._ray import run_ray
from biris.experiments.kinds import execute, get_kind
from biris.experiments.store import Store
from biris.experiments.sweep import Job, Sweep, check_resource

BACKENDS = ("local", "ray")
"""Where ``run_sweep`` runs jobs: ``"local"`` (a process pool) or ``"ray"`` (a Ray task each)."""


@dataclass
class SweepProgress:
    """One status line on stderr: jobs done/total, failures, elapsed, ETA, what runs."""

    name: str
    total: int
    done: int = 0  # finished before this run or in it (by any process, as the store says)
    failed: int = 0
    workers: int = 1  # jobs this process runs at once
    elsewhere: int = 0  # jobs of the sweep that other processes are running (the store)
    stream: object = None
    enabled: bool = True
    every_s: float = 1.0
    # () -> (jobs of the sweep done, jobs other processes run), from a store that other
    # processes share: asked at each finished job and every poll_every_s in between
    poll: Callable[[], tuple[int, int]] | None = None
    poll_every_s: float = 30.0
    start: float = field(default_factory=time.perf_counter)
    finished_here: int = 0
    fraction_running: dict = field(default_factory=dict)
    message: str = ""
    _last: float = 0.0
    _polled: float = -math.inf

    @property
    def out(self):
        """The stream the line is written to (stderr unless given)."""
        return self.stream or sys.stderr

    def eta(self) -> float:
        """Seconds left, from this run's pace, shared with other processes on the same store.

        Returns:
          The estimate (inf before any progress).
        """
        elapsed = time.perf_counter() - self.start
        progress = self.finished_here + sum(self.fraction_running.values())
        remaining = self.total - self.done - self.failed - sum(self.fraction_running.values())
        # other processes on the same store share the remaining jobs, at this one's pace
        share = self.workers / (self.workers + self.elsewhere)
        return elapsed / progress * remaining * share if progress > 0 else math.inf

    def refresh(self) -> None:
        """Take the counts of jobs done and run elsewhere from ``poll`` (if any)."""
        if self.poll is not None:
            self.done, self.elsewhere = self.poll()
            self._polled = time.perf_counter()

    def show(self, force: bool = False, newline: bool = False) -> None:
        """Redraw the line (on a terminal every ``every_s``, else every 30 s, unless ``force``).

        Args:
          force: draw now.
          newline: end the line (at the end of the sweep).
        """
        if not self.enabled:
            return
        now = time.perf_counter()
        tty = is_terminal(self.out)
        if not force and now - self._last < (self.every_s if tty else 30.0):
            return
        self._last = now
        if now - self._polled >= self.poll_every_s:  # a process started or ended since
            self.refresh()
        line = (
            f"[{self.name}] {self.done}/{self.total} jobs done, {self.failed} failed | "
            f"elapsed {hms(now - self.start)} | ETA {hms(self.eta())}"
            + (f" | {self.message}" if self.message else "")
        )
        draw_line(self.out, line, tty=tty, end=newline)

    def job_progress(self, job_id: str, fraction: float, message: str) -> None:
        """A running job reports its progress.

        Args:
          job_id: the job.
          fraction: its share done, in [0, 1].
          message: its status.
        """
        self.fraction_running[job_id] = min(max(fraction, 0.0), 1.0)
        self.message = message
        self.show()

    def job_finished(self, job_id: str, ok: bool, message: str = "") -> None:
        """A job has finished, done or failed.

        Args:
          job_id: the job.
          ok: True when done.
          message: its last status.
        """
        self.fraction_running.pop(job_id, None)
        self.finished_here += 1
        if ok:
            self.done += 1
        else:
            self.failed += 1
        self.refresh()  # the store's counts, other processes' work included
        self.message = message
        self.show(force=True, newline=not ok)


@dataclass
class SweepOutcome:
    """What ``run_sweep`` did: jobs in the sweep, already done, run now, failed (label and
    error), not started (``stop_after_s``), and the wall time.
    """

    name: str
    total: int
    skipped: int  # already done before this run
    ran: int  # run to the end (done or failed) by this process
    failed: list[tuple[str, str]]  # (label, error)
    wall_s: float
    not_started: int = 0  # left pending because the stop_after time had passed, and
    # neither done nor running in another process by the end

    def summary(self) -> str:
        """The outcome in a few lines, as ``biris sweep`` prints it.

        Returns:
          The text.
        """
        text = (
            f"sweep {self.name}: {self.total} jobs, {self.skipped} already done, "
            f"{self.ran} run now ({len(self.failed)} failed) in {self.wall_s:.1f} s"
        )
        if self.not_started:
            text += (
                f"; {self.not_started} not started (the --stop-after time had passed): "
                "the next run of the same command starts them"
            )
        for label, err in self.failed:
            text += f"\n  failed: {label}: {err.splitlines()[-1] if err else ''}"
        return text


def _first(*values):
    return next((v for v in values if v is not None), None)


def events_text(events: list[dict]) -> str:
    """The events of a job as its line in the progress display ends with them.

    Args:
      events: its ``JobResult.events``, each with ``event`` (a name) and ``text``.

    Returns:
      ``", diverged (TEXT; TEXT), NAME (TEXT)"``: the events of one name together, in
      the order they first come; ``""`` for none.
    """
    texts: dict[str, list[str]] = {}
    for e in events:
        texts.setdefault(str(e.get("event", "event")), []).append(str(e.get("text", "")))
    return "".join(f", {name} ({'; '.join(t)})" for name, t in texts.items())


def _done_and_elsewhere(store: Store, ids: list[str]) -> tuple[int, int]:
    """Of these jobs, how many are done and how many another live process is running."""
    if not ids:
        return 0, 0
    done = sum(v == "done" for v in store.status(ids).values())
    return done, store.running_elsewhere(ids)


_clock = time.perf_counter  # the sweep's clock (wall_s, --stop-after); tests replace it


def default_workers(kind: str) -> int:
    """The default number of jobs at once for a kind: its ``default_workers``, or one per
    core (a training job uses one core; a MiniGrid cell every core, through XLA).

    Args:
      kind: the jobs' kind (a name or a ``"module:Class"`` path).

    Returns:
      The number of jobs.
    """
    return get_kind(kind).default_workers or max(1, os.cpu_count() or 1)


def check_run_options(
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    stop_after_s: float | None = None,
) -> None:
    """The options of ``run_sweep``, checked before any store is opened or job started.

    Args:
      backend: ``"local"`` or ``"ray"``.
      workers: jobs at once (>= 1), or None.
      address: a Ray cluster's address (Ray only), or None.
      stop_after_s: seconds after which no job starts (>= 0), or None.

    Raises:
      InputError: naming the option, what it got and what is allowed.
    """
    if backend not in BACKENDS:
        raise InputError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if workers is not None and (isinstance(workers, bool) or int(workers) < 1):
        raise InputError(f"workers must be >= 1, got {workers}")
    if address is not None and backend != "ray":
        raise InputError("--address is for --backend ray")
    if stop_after_s is not None:
        if isinstance(stop_after_s, bool) or not 0 <= stop_after_s < math.inf:
            raise InputError(f"stop-after must be a time >= 0 and finite, got {stop_after_s!r}")
    if backend == "ray" and importlib.util.find_spec("ray") is None:
        raise InputError("--backend ray needs Ray: python -m pip install -e '.[ray]'")


def run_sweep(
    sweep: Sweep,
    store: Store,
    *,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    retries: int = 1,
    progress: bool = True,
    stream=None,
    stop_after_s: float | None = None,
    checkpoint_root: str | None = None,
    cpus_per_job: float | None = None,
    gpus_per_job: float | None = None,
) -> SweepOutcome:
    """Run every job of ``sweep`` that the store does not hold as done.

    A job's result is written in one transaction when it ends; a killed sweep loses only
    its running jobs, which the next run starts again.

    Args:
      sweep: the expanded ``Sweep``.
      store: the open ``Store`` (the sweep is added to it).
      backend: ``"local"`` or ``"ray"``.
      workers: jobs at once (default: ``default_workers``; Ray: its CPUs).
      address: a Ray cluster's address, or None for a local Ray instance.
      retries: times a Ray task whose worker died is retried.
      progress: show the progress line.
      stream: where the progress line goes (default: stderr).
      stop_after_s: start no job once this many seconds have passed since the call; the
        jobs running then finish, the rest stay pending. For a machine or a cluster
        allocation of known length, whose end would otherwise cut a job off.
      checkpoint_root: where each MuJoCo job with checkpoint_every keeps its checkpoint,
        ROOT/<job_id>, and resumes from it wherever it runs: a folder every node can reach,
        or a pyarrow/fsspec URI (default: the sweep file's, else STORE.checkpoints).
      cpus_per_job: CPUs each Ray task asks for (default: the sweep file's, else 1).
      gpus_per_job: GPUs each Ray task asks for (default: the sweep file's, else none).

    Returns:
      The ``SweepOutcome``.
    """
    check_run_options(backend, workers, address, stop_after_s)
    resources, root = _run_settings(sweep, backend, checkpoint_root, cpus_per_job, gpus_per_job)
    workers = default_workers(sweep.kind) if workers is None else int(workers)
    store.check()  # never resume into a damaged store: "done" there may not be done
    store.add_sweep(sweep)
    status = store.status(j.job_id for j in sweep.jobs)
    todo = [j for j in sweep.jobs if status.get(j.job_id) != "done"]
    skipped = len(sweep.jobs) - len(todo)
    ids = [j.job_id for j in sweep.jobs]

    def poll() -> tuple[int, int]:  # other processes may share the store
        return _done_and_elsewhere(store, ids)

    bar = SweepProgress(
        sweep.name,
        len(sweep.jobs),
        done=skipped,
        stream=stream,
        enabled=progress,
        workers=workers,
        poll=poll,
    )
    bar.show(force=True)
    start = _clock()
    finish = _Finish(store, bar)
    left: list[Job] = []  # jobs not started here for --stop-after

    def may_start() -> bool:
        return stop_after_s is None or _clock() - start < stop_after_s

    with sigterm_as_interrupt():  # SIGTERM unwinds the sweep as Ctrl-C does
        if todo and backend == "ray":
            left = run_ray(
                todo, store, finish, workers, address, retries, bar, root, resources, may_start
            )
        elif todo and workers == 1:
            left = _run_here(todo, store, finish, bar, may_start, root)
        elif todo:
            left = run_pool(todo, store, finish, workers, bar, may_start, root)
    bar.show(force=True, newline=True)
    # of the jobs this process left, another process sharing the store may have run some
    # or be running them: only the rest wait for the next run of the command
    done, elsewhere = _done_and_elsewhere(store, [j.job_id for j in left])
    wall_s, not_started = _clock() - start, len(left) - done - elsewhere
    return SweepOutcome(
        sweep.name, len(sweep.jobs), skipped, finish.ran, finish.failed, wall_s, not_started
    )


def _run_settings(sweep: Sweep, backend: str, checkpoint_root, cpus_per_job, gpus_per_job):
    """The resources each Ray task asks for and the checkpoint root, from the options, else
    the sweep file (checked: InputError)."""
    if backend != "ray" and (cpus_per_job is not None or gpus_per_job is not None):
        raise InputError("--cpus-per-job and --gpus-per-job are for --backend ray")
    resources = {
        "num_cpus": check_resource("cpus_per_job", _first(cpus_per_job, sweep.cpus_per_job)),
        "num_gpus": check_resource("gpus_per_job", _first(gpus_per_job, sweep.gpus_per_job)),
    }
    root = _first(checkpoint_root, sweep.checkpoint_root)
    return resources, None if root is None else check_root(root)


class _Finish:
    """What happens when a job ends, whatever ran it: its result (or its error) written to
    the store in one transaction, its checkpoint cleared, and its line of progress ended
    (with the events of its result)."""

    def __init__(self, store: Store, bar: SweepProgress):
        self.store, self.bar = store, bar
        self.rev = git_revision()
        self.ran = 0  # jobs run to the end here
        self.failed: list[tuple[str, str]] = []  # (label, error)

    def __call__(self, job: Job, result=None, err: str | None = None, ck: str | None = None):
        self.ran += 1
        if err is None:
            self.store.record(job, result, self.rev)
            clear_checkpoint(ck)
        else:
            self.store.fail(job, err)
            self.failed.append((job.label, err))
        what = "FAILED" if err is not None else "done" + events_text(result.events)
        self.bar.job_finished(
            job.job_id, err is None, f"{what}: {job.label} seeds {job.seeds[0]}..{job.seeds[-1]}"
        )


def _run_here(todo, store, finish, bar, may_start, root=None) -> list[Job]:
    """Run ``todo`` one after the other in this process; returns the jobs not started
    because ``may_start()`` said no."""
    claims = Claims(store)
    try:
        for i, job in enumerate(todo):
            if not may_start():
                return todo[i:]
            if not claims.claim(job):
                continue
            ck = checkpoint_dir(store, job, root)
            try:
                result = execute(
                    job.to_json(), ck, lambda f, m, j=job: bar.job_progress(j.job_id, f, m)
                )
            except Exception as err:  # recorded as failed; the sweep goes on
                finish(job, err=error_text(err))
            else:
                finish(job, result, ck=ck)
            claims.done(job)
    except BaseException:  # Ctrl-C, SIGTERM: the job is pending again
        claims.release_all()
        raise
    return []
