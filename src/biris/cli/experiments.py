"""``biris sweep``, ``status``, ``export``, ``import`` and ``report``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

from biris._checks import check_output_dir, check_output_file
from biris._format import Output, markdown_table
from biris.cli._pipeline import shipped_sweep_path
from biris.cli._preflight import OutputPath, preflight
from biris.errors import InputError

DEFAULT_STORE = Path("out/biris.db")


def _flat(values) -> list[str]:
    """The values of a repeatable option (``--set a=1 b=2 --set c=3``), in order."""
    return [v for group in values for v in ((group,) if isinstance(group, str) else group)]


@dataclass
class SweepCommand:
    """Run a sweep file; finished jobs in the store are skipped, so a killed sweep resumes.
    A sweep file is configuration that can name code: a kind given as 'module:Class' is
    imported to check the sweep, which runs that module's code, also under --dry-run."""

    file: tyro.conf.Positional[Path]
    """The sweep's TOML file, or the name of a shipped one (table1, table2, tradeoff,
    grad_steps, ablate_clip, ablate_alpha, smoke, reduced/...: see sweeps/)."""
    store: Path = DEFAULT_STORE
    """SQLite results store (created if missing)."""
    backend: Literal["local", "ray"] = "local"
    """local: this machine (a process pool of --workers); ray: one Ray task per job."""
    workers: int | None = None
    """Parallel jobs (None: 1 for minigrid jobs, which use every core already, else the
    number of cores). For ray without --address: the CPUs of the local Ray instance."""
    address: str | None = None
    """Ray: the address of an existing cluster (e.g. ray://head:10001 or auto)."""
    retries: int = 1
    """Ray: times a task whose worker died is retried."""
    set: tyro.conf.UseAppendAction[tuple[tuple[str, ...], ...]] = ()
    """Overrides, key=value (TOML values): seeds=3, steps=20000, env='["Hopper-v5"]'; several
    after one --set, or --set repeated (they add up; a key given twice: the last wins)."""
    dry_run: bool = False
    """List the jobs, what the store already holds and each job's estimated time (from the
    steps/s that done jobs of the same kind measured, in the store and in the committed
    docs/results/store), with the total; run nothing, write nothing."""
    progress: bool = True
    """Show the progress line (jobs done/total, failures, ETA, the running job)."""
    stop_after: float | None = None
    """Minutes: start no job after this time; running jobs finish, the rest stay pending
    for the next run. For a machine or allocation of known length: its length
    less one job's duration, so that no job is cut off before it finishes."""
    checkpoint_root: str | None = None
    """Where MuJoCo jobs with checkpoint_every keep checkpoints, ROOT/<job_id>, and resume
    from them on any node: a folder every node reaches, or a pyarrow/fsspec URI (s3://...,
    gs://...). Default: the sweep file's checkpoint_root, else STORE.checkpoints."""
    cpus_per_job: float | None = None
    """Ray: CPUs each job's task asks for (fractions allowed; default: the sweep file's,
    else 1)."""
    gpus_per_job: float | None = None
    """Ray: GPUs each job's task asks for (e.g. 0.25: four jobs share a GPU; default: the
    sweep file's, else none). On a GPU, batch a cell's seeds in one job (seed_group)."""

    def run(self) -> str | Output:
        from biris.experiments.runner import check_run_options, run_sweep
        from biris.experiments.store import Store
        from biris.experiments.sweep import load_sweep

        if isinstance(self.retries, bool) or self.retries < 0:
            raise InputError(f"retries must be >= 0, got {self.retries}")
        stop_after_s = None
        if self.stop_after is not None:
            if not 0 <= self.stop_after < math.inf:
                raise InputError(f"--stop-after must be minutes >= 0, got {self.stop_after}")
            stop_after_s = 60.0 * self.stop_after
        check_run_options(self.backend, self.workers, self.address, stop_after_s)
        path = self.file
        if not path.exists() and path.suffix == "":  # the name of a shipped sweep
            path = shipped_sweep_path(str(path))
        sweep = load_sweep(path, _flat(self.set))  # every job checked before any work
        if self.dry_run:
            from biris.experiments.estimate import dry_run_text

            status = {}
            if self.store.exists():
                with Store(self.store, create=False, readonly=True) as st:
                    st.check()
                    status = st.status()
            run = _run_settings(self, sweep)
            text = dry_run_text(
                sweep,
                status,
                self.store,
                backend=self.backend,
                workers=self.workers,
                cpus_per_job=run["cpus_per_job"],
                gpus_per_job=run["gpus_per_job"],
            )
            if ":" in sweep.kind:  # a kind of one's own: its module ran to check the sweep
                text += (
                    f"\nnote: kind {sweep.kind!r} is code: checking this sweep imported "
                    f"{sweep.kind.partition(':')[0]!r}, which ran that module (as every "
                    "worker will)"
                )
            return text
        run = _run_settings(self, sweep)  # checked before the store is opened
        root = "--checkpoint-root" if self.checkpoint_root is not None else "checkpoint_root"
        preflight(  # the store opens (or is made) after the checks
            [
                OutputPath("--store", self.store, "store"),
                OutputPath(root, run["checkpoint_root"], "checkpoint-root"),
            ]
        )
        with Store(self.store) as st:
            outcome = run_sweep(
                sweep,
                st,
                backend=self.backend,
                workers=self.workers,
                address=self.address,
                retries=self.retries,
                progress=self.progress,
                stop_after_s=stop_after_s,
                **run,
            )
        text = outcome.summary() + f"\nstore: {self.store}"
        if outcome.failed:  # a result, as a diverged run is: printed, with exit status 1
            return Output(text + "\n(re-run to retry the failed jobs)", 1)
        return text


def _run_settings(cmd: SweepCommand, sweep) -> dict:
    """--checkpoint-root, --cpus-per-job and --gpus-per-job, checked (ValueError)."""
    from biris._locations import check_root
    from biris.experiments.sweep import check_resource

    if cmd.backend != "ray" and (cmd.cpus_per_job is not None or cmd.gpus_per_job is not None):
        raise InputError("--cpus-per-job and --gpus-per-job are for --backend ray")
    root = cmd.checkpoint_root if cmd.checkpoint_root is not None else sweep.checkpoint_root
    name = "--checkpoint-root" if cmd.checkpoint_root is not None else "checkpoint_root"
    return {
        "checkpoint_root": None if root is None else check_root(root, name),
        "cpus_per_job": check_resource("cpus_per_job", cmd.cpus_per_job),
        "gpus_per_job": check_resource("gpus_per_job", cmd.gpus_per_job),
    }


@dataclass
class StatusCommand:
    """What a store holds: its sweeps and their jobs' states, with failures' errors and the
    runs that diverged (a NaN loss: recorded, with their evaluations before it)."""

    store: tyro.conf.Positional[Path] = DEFAULT_STORE
    forget: tyro.conf.UseAppendAction[tuple[tuple[str, ...], ...]] = ()
    """First drop these sweeps (e.g. ones a larger sweep supersedes); their jobs stay until
    --prune, and stay for good where another sweep holds them. Several after one --forget,
    or --forget repeated."""
    prune: bool = False
    """First delete the jobs no sweep holds any more (older versions of a sweep's jobs)."""

    def run(self) -> str:
        from biris.agents.result import diverged_records, diverged_text
        from biris.experiments.store import Store

        forget = _flat(self.forget)
        writes = bool(forget) or self.prune  # else only reads: a read-only store will do
        with Store(self.store, create=False, readonly=not writes) as st:
            st.check()  # a damaged store is said to be, before it is read or changed
            for name in forget:
                st.forget(name)
            pruned = st.prune() if self.prune else None
            rows, notes = [], []  # failed and diverged jobs, a line each
            for sw in st.sweeps():
                rows.append(
                    {
                        "sweep": sw["sweep"],
                        "kind": sw["kind"],
                        "layout": sw["layout"],
                        **st.counts(sw["sweep"]),
                    }
                )
                jobs = st.jobs(sw["sweep"])
                notes += [
                    f"failed: {sw['sweep']}: {j['label']} seeds {j['seeds']}: "
                    f"{(j['error'] or '').splitlines()[0]}"
                    for j in jobs
                    if j["status"] == "failed"
                ]
                notes += [
                    f"diverged: {sw['sweep']}: {j['label']} seeds {j['seeds']}: " + diverged_text(d)
                    for j in jobs
                    if j["status"] == "done"
                    for d in diverged_records(j["info"], j["seeds"])
                ]
        head = "".join(f"forgot sweep {name}\n" for name in forget)
        head += "" if pruned is None else f"pruned {pruned} jobs no sweep holds\n"
        return head + markdown_table(rows) + "".join(f"\n{line}" for line in notes)


@dataclass
class ExportCommand:
    """Write every table of a store as CSV (or Parquet) files: jobs, sweeps, metrics, ...,
    and manifest.json (each file's rows and sha256), into a new folder that replaces the
    folder of --out whole at the end: an interrupted export leaves the old one as it was."""

    store: tyro.conf.Positional[Path]
    out: Path = Path("out/export")
    """The export's folder: new, empty, or an earlier export (a folder holding other
    files is refused, as the export replaces it whole)."""
    format: Literal["csv", "parquet"] = "csv"
    digits: int | None = None
    """CSV: write floats with this many significant digits (default: exactly)."""

    def run(self) -> str:
        from biris.experiments.export import check_export_options, check_export_target
        from biris.experiments.store import Store

        check_export_options(self.format, self.digits)
        check_output_dir("--out", self.out)
        check_export_target(self.out)  # before the store is opened (its -wal, -shm beside)
        with Store(self.store, create=False, readonly=True) as st:
            paths = st.export(self.out, self.format, self.digits)
        return "wrote " + ", ".join(str(p) for p in paths)


@dataclass
class ImportCommand:
    """Read a CSV export back into a new store file, e.g. to resume committed sweeps on a
    new machine: finished jobs are skipped by the next ``biris sweep``. Every row and
    file is checked against the export's manifest.json; the store is built beside its
    path and renamed into place when complete, so an interrupted import leaves none."""

    source: tyro.conf.Positional[Path]
    """A folder written by ``biris export`` (CSV)."""
    store: Path = DEFAULT_STORE
    """The new store file (must not exist)."""

    def run(self) -> str:
        from biris.experiments._interrupt import leftovers
        from biris.experiments.store import Store

        if self.store.exists():
            raise InputError(f"{self.store} exists; import into a new store file")
        check_output_file("--store", self.store)
        left = leftovers(self.store, "import")  # of an import killed before: removed now
        # built beside the store and renamed into place when complete: nothing half-made
        with Store.from_export(self.source, self.store) as st:
            n = len(st.rows("jobs"))
        left = [p for p in left if not p.name.endswith(("-wal", "-shm"))]
        note = "".join(f"\nremoved {p}, left by an interrupted import" for p in left)
        return f"imported {n} jobs into {self.store}{note}"


@dataclass
class ReportCommand:
    """Markdown + self-contained HTML report (tables, figures, rliable aggregates)."""

    source: tyro.conf.Positional[Path]
    """A store file, or a folder with a CSV export of one (e.g. docs/results/store)."""
    out: Path = Path("out/report")
    """Output folder: report.md, report.html, summary.json, figures/*.png."""
    reps: int = 2000
    """Bootstrap resamples of the rliable CIs."""

    def run(self) -> str:
        from biris.report import build_report

        check_output_dir("--out", self.out)
        paths = build_report(self.source, self.out, reps=self.reps)
        return "wrote " + ", ".join(str(p) for p in paths)
