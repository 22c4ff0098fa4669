"""How long a sweep's jobs take, from what finished jobs of the same kind measured.

A job of a kind with a ``rate_basis`` (MuJoCo) takes its ``steps`` over the median
``steps_per_s`` that done jobs with the same task, label (algorithm x replay x BIRIS and
its notes), seed-group size, network widths and batch size recorded (the whole run:
warm-up and evaluations included); failing that, over the jobs of the same label on
other tasks. Any other kind's is the median
``wall_s`` of done jobs of the same kind, label and seed-group size. The measurements come
from the store the sweep writes to and from the committed export ``docs/results/store``
(a 2-core CPU, no GPU, two jobs running at a time; see docs/results.md), when present.
Nothing is invented: a job with no such measurement has no estimate.
"""

from __future__ import annotations

import csv
import json
import statistics
from dataclasses import dataclass
from pathlib import Path

from biris.experiments.kinds import RateBasis, current_name, get_kind

COMMITTED = Path(__file__).resolve().parents[3] / "docs" / "results" / "store"
"""The committed results store (a CSV export), whose done jobs time the estimates too."""
COMMITTED_NOTE = "docs/results/store (a 2-core CPU, no GPU, two jobs at a time)"
"""Where the committed store's times were measured, as the dry run says it."""


@dataclass(frozen=True)
class Measured:
    """A done job's kind, label, seed count, parameters and stored info (its wall time), and
    the store it came from.
    """

    kind: str
    label: str
    n_seeds: int
    params: dict
    info: dict
    source: str


def _rows_of_export(folder: Path):
    path = folder / "jobs.csv"
    if not path.is_file():
        return
    csv.field_size_limit(1 << 30)
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row.get("status") != "done":
                continue
            try:
                yield (
                    row["kind"],
                    row["label"],
                    json.loads(row["seeds"]),
                    json.loads(row["params"]),
                    json.loads(row["info"] or "{}"),
                )
            except (KeyError, ValueError):  # a row this reader cannot use: no measurement
                continue


def _rows_of_store(path: Path):
    from biris.experiments.store import Store

    try:
        with Store(path, create=False) as st:
            jobs = st.jobs(status="done")
    except Exception:  # not a store this biris reads: it measures nothing
        return
    for j in jobs:
        yield j["kind"], j["label"], j["seeds"], j["params"], j["info"]


def measurements(store: Path | None = None, committed: Path | None = COMMITTED) -> list[Measured]:
    """Done jobs of ``store`` (if it exists) and of the committed export (if present).

    Args:
      store: a store file, or None.
      committed: the committed CSV export, or None.

    Returns:
      One ``Measured`` per done job.
    """
    out = []
    sources = []
    if store is not None and Path(store).is_file():
        sources.append((str(store), _rows_of_store(Path(store))))
    if committed is not None and Path(committed).is_dir():
        sources.append(
            (
                COMMITTED_NOTE if committed == COMMITTED else str(committed),
                _rows_of_export(Path(committed)),
            )
        )
    for name, rows in sources:
        for kind, label, seeds, params, info in rows:
            if isinstance(info, dict) and isinstance(params, dict) and isinstance(seeds, list):
                # an export may name a kind by a former name (the store's jobs say it now)
                kind = current_name(kind)
                out.append(Measured(kind, label, len(seeds), params, info, name))
    return out


@dataclass(frozen=True)
class Estimate:
    """A job's estimated seconds (None when nothing measured fits) and what the figure rests on."""

    seconds: float | None
    basis: str  # what the figure rests on, in a few words (or why there is none)
    sources: tuple[str, ...] = ()


def estimate(job, measured: list[Measured]) -> Estimate:
    """One ``Job``'s time, and what it rests on.

    The median wall time of done jobs of the same kind, label and seed-group size; for a
    kind with a ``rate_basis`` (mujoco), the job's steps over the median steps/s of those
    whose basis is alike (the widths and batch size), of near ones (the task) where any.

    Args:
      job: the ``Job``.
      measured: what ``measurements`` returned.

    Returns:
      The ``Estimate``.
    """
    n = len(job.seeds)
    kind = get_kind(job.kind)
    basis = kind.rate_basis(job.params)
    if basis is not None:
        return _from_rate(job, kind, basis, measured)
    like = [
        m
        for m in measured
        if m.kind == job.kind
        and m.label == job.label
        and m.n_seeds == n
        and isinstance(m.info.get("wall_s"), int | float)
    ]
    if not like:
        return Estimate(None, "no measurement")
    wall = statistics.median(m.info["wall_s"] for m in like)
    return Estimate(wall, f"wall time of {len(like)} jobs", tuple(sorted({m.source for m in like})))


def _from_rate(job, kind, basis: RateBasis, measured: list[Measured]) -> Estimate:
    """A job's steps over the median steps/s of like done jobs (near ones, where any)."""
    same = [
        (m, kind.rate_basis(m.params))
        for m in measured
        if m.kind == job.kind
        and m.label == job.label
        and m.n_seeds == len(job.seeds)
        and isinstance(m.info.get("steps_per_s"), int | float)
        and m.info["steps_per_s"] > 0
    ]
    alike = [(m, b) for m, b in same if b.like == basis.like]
    near = [m for m, b in alike if b.near == basis.near]
    pool = near or [m for m, _ in alike]
    if not pool:
        return Estimate(None, "no measurement")
    rate = statistics.median(m.info["steps_per_s"] for m in pool)
    where = "" if near else " on other tasks"
    return Estimate(
        basis.steps / rate,
        f"{rate:.0f} steps/s, {len(pool)} jobs{where}",
        tuple(sorted({m.source for m in pool})),
    )


def hours(seconds: float | None) -> str:
    """A duration as the dry run prints it.

    Args:
      seconds: the duration, or None.

    Returns:
      ``"?"``, minutes (``"4.5 min"``) below 6 minutes, else hours (``"1.25 h"``).
    """
    if seconds is None:
        return "?"
    return f"{seconds / 3600:.2f} h" if seconds >= 360 else f"{seconds / 60:.1f} min"


def summary(
    jobs,
    estimates: list[Estimate],
    *,
    jobs_at_once: int | None = None,
    cpus_per_job=None,
    gpus_per_job=None,
) -> str:
    """The lines under the job table: the total, what it rests on, what it leaves out.

    Args:
      jobs: the jobs to run.
      estimates: their ``Estimate``.
      jobs_at_once: jobs run at once (the total is divided among them), or None.
      cpus_per_job: Ray's CPUs per job, or None.
      gpus_per_job: Ray's GPUs per job, or None.

    Returns:
      The lines, joined.
    """
    known = [e.seconds for e in estimates if e.seconds is not None]
    missing = len(estimates) - len(known)
    if not known:
        lines = [
            f"estimated job time: none of the {len(jobs)} jobs has a measurement to "
            "estimate from (done jobs of the same kind, label and seed-group size; "
            "for mujoco also the network widths and batch size)"
        ]
    else:
        total = sum(known)
        lines = [
            f"estimated job time: {hours(total)} in all ({len(known)} of {len(jobs)} jobs"
            + (f"; {missing} without a measurement" if missing else "")
            + ")"
        ]
        sources = sorted({src for e in estimates for src in e.sources})
        lines.append(
            "from the median steps/s (mujoco; else wall time) of done jobs with the same "
            "label and seed-group size (mujoco: widths and batch too; the same task, else "
            f"other tasks), measured in {' and '.join(sources)}"
        )
        if cpus_per_job is not None:
            lines.append(
                f"CPU-hours at {cpus_per_job:g} CPUs a job: "
                f"{total * cpus_per_job / 3600:.1f} (the rates were measured "
                "with one core a job)"
            )
        if jobs_at_once:
            lines.append(
                f"wall time with {jobs_at_once} jobs at a time: about "
                f"{hours(total / min(jobs_at_once, len(known)))}"
            )
    if gpus_per_job:
        lines.append(
            "no GPU was measured: these are CPU figures; a GPU's time is not "
            "estimated here (docs/guide.md, 'Running on a cluster', gives a model)"
        )
    return "\n".join(lines)


def dry_run_text(
    sweep,
    status: dict,
    store,
    *,
    backend="local",
    workers=None,
    cpus_per_job=None,
    gpus_per_job=None,
) -> str:
    """``biris sweep --dry-run``: the jobs, their state in the store, their estimated times and
    what those rest on, and the total.

    Args:
      sweep: the ``Sweep``.
      status: ``{job id: status}`` of the store (empty for a new one).
      store: the store's path.
      backend: ``"local"`` or ``"ray"``.
      workers: parallel jobs, or None (the backend's default).
      cpus_per_job: Ray's CPUs per job, or None.
      gpus_per_job: Ray's GPUs per job, or None.

    Returns:
      The text.
    """
    from biris._format import markdown_table
    from biris.experiments.runner import default_workers

    measured = measurements(store)
    times = [estimate(j, measured) for j in sweep.jobs]
    rows = [
        {
            "job": j.job_id,
            "label": j.label,
            "seeds": f"{j.seeds[0]}..{j.seeds[-1]}",
            "status": status.get(j.job_id, "new"),
            "est. time": hours(t.seconds),
            "from": t.basis,
        }
        for j, t in zip(sweep.jobs, times)
    ]
    at_once = (workers or default_workers(sweep.kind)) if backend == "local" else workers
    cpus = cpus_per_job if cpus_per_job is not None else sweep.cpus_per_job
    gpus = gpus_per_job if gpus_per_job is not None else sweep.gpus_per_job
    notes = summary(sweep.jobs, times, jobs_at_once=at_once, cpus_per_job=cpus, gpus_per_job=gpus)
    head = f"sweep {sweep.name} ({sweep.kind}): {len(sweep.jobs)} jobs\n\n"
    return head + markdown_table(rows) + "\n\n" + notes
