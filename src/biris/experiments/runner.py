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

import contextlib
import importlib.util
import math
import multiprocessing as mp
import os
import sqlite3
import sys
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

from biris._progress import draw_line, hms, is_terminal
from biris._provenance import git_revision
from biris.agents.checkpoint import CheckpointDir, check_root
from biris.agents.checkpoint import join as join_location
from biris.agents.result import diverged_records, diverged_text
from biris.errors import InputError
from biris.experiments._interrupt import sigterm_as_interrupt
from biris.experiments.kinds import execute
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


def _error_text(err: BaseException) -> str:
    tb = "".join(traceback.format_exception(type(err), err, err.__traceback__))
    return f"{type(err).__name__}: {err}\n{tb[-4000:]}"


def _done_and_elsewhere(store: Store, ids: list[str]) -> tuple[int, int]:
    """Of these jobs, how many are done and how many another live process is running."""
    if not ids:
        return 0, 0
    done = sum(v == "done" for v in store.status(ids).values())
    return done, store.running_elsewhere(ids)


def _checkpoint_dir(store: Store, job: Job, root: str | None = None) -> str | None:
    """ROOT/<job_id> of a MuJoCo job with checkpoint_every (ROOT: ``root``, by default the
    folder STORE.checkpoints beside the store, made absolute for jobs on other nodes)."""
    if job.kind != "mujoco" or not job.params.get("checkpoint_every"):
        return None
    if root is None:
        if store.path == ":memory:":
            return None
        root = str(Path(store.path + ".checkpoints").absolute())
    return join_location(root, job.job_id)


def _clear_checkpoint(path: str | None) -> None:
    if path is not None:
        CheckpointDir(path).remove()


_clock = time.perf_counter  # the sweep's clock (wall_s, --stop-after); tests replace it


def default_workers(kind: str) -> int:
    """The default number of jobs at once for a kind.

    table1 jobs use every core through XLA already; training jobs one core each.

    Args:
      kind: the jobs' kind.

    Returns:
      1 for table1, else the number of cores.
    """
    return 1 if kind == "table1" else max(1, os.cpu_count() or 1)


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
    if backend != "ray" and (cpus_per_job is not None or gpus_per_job is not None):
        raise InputError("--cpus-per-job and --gpus-per-job are for --backend ray")
    resources = {
        "num_cpus": check_resource("cpus_per_job", _first(cpus_per_job, sweep.cpus_per_job)),
        "num_gpus": check_resource("gpus_per_job", _first(gpus_per_job, sweep.gpus_per_job)),
    }
    root = _first(checkpoint_root, sweep.checkpoint_root)
    root = None if root is None else check_root(root)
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
    failed: list[tuple[str, str]] = []
    rev = git_revision()
    ran = 0  # jobs run to the end here
    left: list[Job] = []  # jobs not started here for --stop-after

    def may_start() -> bool:
        return stop_after_s is None or _clock() - start < stop_after_s

    def finish(job: Job, result=None, err: str | None = None, ck: str | None = None):
        nonlocal ran
        ran += 1
        if err is None:
            store.record(job, result, rev)
            _clear_checkpoint(ck)
        else:
            store.fail(job, err)
            failed.append((job.label, err))
        what = "done" if err is None else "FAILED"
        stops = diverged_records(result.info, job.seeds) if err is None else []
        if stops:
            what = f"done, diverged ({'; '.join(diverged_text(d) for d in stops)})"
        bar.job_finished(
            job.job_id, err is None, f"{what}: {job.label} seeds {job.seeds[0]}..{job.seeds[-1]}"
        )

    with sigterm_as_interrupt():  # SIGTERM unwinds the sweep as Ctrl-C does
        if todo and backend == "ray":
            left = _run_ray(
                todo, store, finish, workers, address, retries, bar, root, resources, may_start
            )
        elif todo and workers == 1:
            claims = _Claims(store)
            try:
                for i, job in enumerate(todo):
                    if not may_start():
                        left = todo[i:]
                        break
                    if not claims.claim(job):
                        continue
                    ck = _checkpoint_dir(store, job, root)
                    try:
                        result = execute(
                            job.to_json(), ck, lambda f, m, j=job: bar.job_progress(j.job_id, f, m)
                        )
                    except Exception as err:  # recorded as failed; the sweep goes on
                        finish(job, err=_error_text(err))
                    else:
                        finish(job, result, ck=ck)
                    claims.done(job)
            except BaseException:  # Ctrl-C, SIGTERM: the job is pending again
                claims.release_all()
                raise
        elif todo:
            left = _run_pool(todo, store, finish, workers, bar, may_start, root)
    bar.show(force=True, newline=True)
    # of the jobs this process left, another process sharing the store may have run some
    # or be running them: only the rest wait for the next run of the command
    done, elsewhere = _done_and_elsewhere(store, [j.job_id for j in left])
    not_started = len(left) - done - elsewhere
    return SweepOutcome(
        sweep.name, len(sweep.jobs), skipped, ran, failed, _clock() - start, not_started
    )


# ---- process pool ------------------------------------------------------------------

_QUEUE = None


def _exit_with_parent(parent: int) -> None:
    """In a helper process of the pool: exit once the sweep ``parent`` that started it is
    gone (killed, Ctrl-C), rather than run on with nobody to write its results. The pid
    comes from the parent: read here, it could already be init's."""

    def watch():
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _init_worker(queue, parent: int) -> None:
    global _QUEUE
    _QUEUE = queue
    _exit_with_parent(parent)


def _pool_execute(job: dict, ck: str | None):
    job_id = job.get("job_id")

    def report(fraction, message):
        if _QUEUE is not None:
            _QUEUE.put((job_id, fraction, message))

    return execute(job, ck, report)


class _Claims:
    """The jobs this process claimed and has not finished, all put back to pending on an
    interrupt: also one claimed a moment before it reached a worker (a job is listed
    before its claim, and a release touches only a job this process holds)."""

    def __init__(self, store: Store):
        self.store, self.jobs = store, {}

    def claim(self, job: Job) -> bool:
        self.jobs[job.job_id] = job
        if self.store.claim(job):
            return True
        del self.jobs[job.job_id]
        return False

    def done(self, job: Job) -> None:
        self.jobs.pop(job.job_id, None)

    def release_all(self) -> None:
        for job in self.jobs.values():
            try:
                self.store.release(job)
            except (sqlite3.Error, InputError):  # e.g. a full disk: the error that stopped
                pass  # the sweep is the one to tell; a dead owner's job is pending anyway


def _run_pool(todo, store, finish, workers, bar, may_start, root=None) -> list[Job]:
    """Run ``todo`` on ``workers`` processes; returns the jobs not started because
    ``may_start()`` said no."""
    from multiprocessing.managers import SyncManager

    ctx = mp.get_context("spawn")  # JAX and fork do not mix
    manager = SyncManager(ctx=ctx)
    manager.start(_exit_with_parent, (os.getpid(),))  # its server, too, exits with the sweep
    try:
        queue = manager.Queue()
        pool = ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=_init_worker, initargs=(queue, os.getpid())
        )
        running, pending, claims = {}, list(todo), _Claims(store)
        try:

            def submit():  # claim a job only when a worker is free: "running" means running
                while pending and len(running) < workers and may_start():
                    job = pending.pop(0)
                    if claims.claim(job):
                        ck = _checkpoint_dir(store, job, root)
                        payload = job.to_json() | {"job_id": job.job_id}
                        running[pool.submit(_pool_execute, payload, ck)] = (job, ck)

            submit()
            while running:
                done, _ = wait(list(running), timeout=0.5, return_when=FIRST_COMPLETED)
                while not queue.empty():
                    job_id, fraction, message = queue.get_nowait()
                    bar.job_progress(job_id, fraction, message)
                for fut in done:
                    job, ck = running.pop(fut)
                    try:
                        result = fut.result()
                    except Exception as err:
                        finish(job, err=_error_text(err))
                    else:
                        finish(job, result, ck=ck)
                    claims.done(job)
                submit()
        except BaseException:  # Ctrl-C, SIGTERM: the jobs in flight are pending again
            claims.release_all()
            # stop the workers now (ProcessPoolExecutor has no public way before 3.14)
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()
    finally:
        manager.shutdown()
    return pending


# ---- ray ---------------------------------------------------------------------------


def _ray_execute(job: dict, queue, checkpoint_dir: str | None = None, gpu_share: float = 0.0):
    """A Ray task: run the job (resuming from ``checkpoint_dir`` if it holds a checkpoint),
    sending its progress through a Ray queue to the driver; its info names the node and
    the resources Ray gave it."""
    import ray

    if 0 < gpu_share < 1:  # JAX takes 75 % of a GPU at start: leave the other jobs theirs
        os.environ.setdefault("XLA_PYTHON_CLIENT_MEM_FRACTION", f"{0.9 * gpu_share:.3f}")
    job_id = job["job_id"]

    def report(fraction, message):
        try:
            queue.put_nowait((job_id, fraction, message))
        except Exception:  # a full or closed queue, or one lost with its node: no matter
            pass

    result = execute(job, checkpoint_dir, report)
    context = ray.get_runtime_context()
    result.info["ray_node"] = context.get_node_id()
    result.info["ray_resources"] = context.get_assigned_resources()
    return result


def _init_local_ray(ray, workers: int) -> None:
    """Start a Ray instance for this sweep alone, every server of it listening on
    127.0.0.1 only. Ray turns a node address of 127.0.0.1 into the machine's outside
    address unless clusters are off (its setting for machines that cannot host one), so it
    is off while this instance starts: nothing from another machine can reach it."""
    from ray._private import ray_constants

    kwargs = dict(
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=False,
        num_cpus=workers,
        _node_ip_address="127.0.0.1",
    )
    old = ray_constants.ENABLE_RAY_CLUSTER
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        ray.init(**kwargs)
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = old


def _task_options(resources: dict, retries: int) -> dict:
    """``ray.remote`` options of a job's task (a GPU task gets a fresh worker process, Ray's
    default, so that JAX starts on the GPU Ray gave it and frees it at the end)."""
    opts = {
        "num_cpus": 1 if resources.get("num_cpus") is None else resources["num_cpus"],
        "max_retries": retries,
    }
    if resources.get("num_gpus"):
        opts["num_gpus"] = resources["num_gpus"]
    return opts


def _check_feasible(ray, opts: dict) -> None:
    """A job that asks for more CPUs or GPUs than the Ray cluster has would wait forever."""
    have = ray.cluster_resources()
    for key, name in (("num_cpus", "CPU"), ("num_gpus", "GPU")):
        if opts.get(key, 0) > have.get(name, 0):
            flag = "--cpus-per-job" if name == "CPU" else "--gpus-per-job"
            raise InputError(
                f"{flag} {opts[key]:g}: the Ray cluster has {have.get(name, 0):g} "
                f"{name}s in all, so no job could start"
            )


def _run_ray(
    todo,
    store,
    finish,
    workers,
    address,
    retries,
    bar,
    root=None,
    resources=None,
    may_start=lambda: True,
) -> list[Job]:
    """Run ``todo`` as Ray tasks, as many at once as the cluster's CPUs and GPUs hold (a
    job is claimed when its task is submitted, so another driver sharing the store takes
    the rest); returns the jobs not started because ``may_start()`` said no."""
    try:
        import ray
        from ray.util.queue import Queue
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
    except ImportError:
        raise InputError("--backend ray needs Ray: python -m pip install -e '.[ray]'") from None
    resources = resources or {}
    started_here = not ray.is_initialized()
    if started_here:
        if address is None:
            _init_local_ray(ray, workers)
        else:
            ray.init(
                address=address,
                include_dashboard=False,
                log_to_driver=False,
                configure_logging=False,
            )
    refs, claims = {}, _Claims(store)
    try:
        opts = _task_options(resources, retries)
        _check_feasible(ray, opts)
        # the progress queue lives on the driver's node, so that losing a worker node does
        # not lose it
        here = NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=True)
        queue = Queue(maxsize=10_000, actor_options={"num_cpus": 0, "scheduling_strategy": here})
        remote = ray.remote(**opts)(_ray_execute)
        share = opts.get("num_gpus", 0.0)
        pending = list(todo)

        def capacity() -> int:  # jobs the cluster runs at once (nodes may join or leave)
            have = ray.cluster_resources()
            n = have.get("CPU", 0) / opts["num_cpus"]
            if share:
                n = min(n, have.get("GPU", 0) / share)
            return max(1, int(n + 1e-9))

        def submit():
            room = capacity()
            while pending and len(refs) < room and may_start():
                job = pending.pop(0)
                if claims.claim(job):
                    ck = _checkpoint_dir(store, job, root)
                    payload = job.to_json() | {"job_id": job.job_id}
                    refs[remote.remote(payload, queue, ck, share)] = (job, ck)

        submit()
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1, timeout=0.5)
            try:
                n = queue.qsize()
                messages = queue.get_nowait_batch(n) if n else []
            except Exception:  # the queue's actor is gone: the jobs go on, unseen
                messages = []
            for job_id, fraction, message in messages:
                bar.job_progress(job_id, fraction, message)
            for ref in done:
                job, ck = refs.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as err:  # RayTaskError wraps the job's own exception
                    finish(job, err=_error_text(err))
                else:
                    finish(job, result, ck=ck)
                claims.done(job)
            submit()
        with contextlib.suppress(Exception):
            queue.shutdown()
        return pending
    except BaseException:  # Ctrl-C, SIGTERM: the jobs in flight are pending again
        claims.release_all()
        raise
    finally:
        if started_here:
            ray.shutdown()
