"""The one pipeline behind ``biris table1 / tradeoff / grad-steps / table2 / ablate``:
the command's shipped sweep (``biris/sweeps/*.toml``, its flags applied), run into a store,
then that sweep's section of the report (Markdown, HTML, figures, CSV).

Every check happens before any work: the sweep is expanded (every job's parameters
checked by its kind), then the command's outputs (``--out``, ``--store``) pass the
preflight (``biris.cli._preflight``) before a job starts. Without
``--store`` the jobs run into a temporary store; with one, finished jobs are skipped,
so the same command resumes.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import tempfile
from importlib import resources
from pathlib import Path

from biris.cli._preflight import OutputPath, preflight
from biris.errors import InputError
from biris.experiments.overrides import format_override
from biris.experiments.sweep import Sweep, did_you_mean, load_spec, load_sweep


class CommandFailed(Exception):
    """A command ran but did not do all that was asked (e.g. some jobs failed); its
    message says what, and the command exits with status 1."""


def shipped_sweeps() -> dict[str, Path]:
    """The sweeps shipped with biris: {name ("table1", "reduced/x"): its file}."""
    root = Path(str(resources.files("biris") / "sweeps"))
    return {p.relative_to(root).with_suffix("").as_posix(): p for p in sorted(root.rglob("*.toml"))}


def listed(option: str, values) -> list:
    """The values of a list option that sets a grid axis (``--tasks``, ``--envs``, ...):
    at least one, or the option is named (not the grid axis it fills)."""
    if not values:
        raise InputError(f"{option} needs at least one value, got none")
    return list(values)


def shipped_sweep_path(name: str) -> Path:
    """The file of a sweep shipped with biris: one of ``shipped_sweeps`` by its name, so
    that no name reaches a file outside the shipped folder.

    Args:
      name: e.g. "table1", "reduced/table2_100k".

    Returns:
      the sweep's TOML file.
    """
    shipped = shipped_sweeps()
    if name not in shipped:
        raise InputError(
            f"no shipped sweep {name!r}{did_you_mean(name, shipped)}; shipped: "
            f"{', '.join(shipped)} (or give the path of a sweep file)"
        )
    return shipped[name]


def shipped_spec(name: str) -> dict:
    """The parsed TOML of a shipped sweep (``shipped_sweep_path``).

    Args:
      name: the shipped sweep's name.

    Returns:
      its spec, as ``load_spec`` reads it.
    """
    return load_spec(shipped_sweep_path(name))


def sweep_of(name: str, overrides: list[str], source: str) -> Sweep:
    """The shipped sweep ``name`` with a command's flags applied as ``--set`` overrides
    (``load_sweep``): every job checked, nothing run yet. The stored spec lists the
    overrides, so that the report does not describe the shipped sweep alone.

    Args:
      name: the shipped sweep's name (``shipped_sweeps``).
      overrides: ``key=value`` strings, as ``biris sweep --set`` takes them.
      source: the command, naming the sweep in errors.

    Returns:
      The expanded ``Sweep``.
    """
    return load_sweep(shipped_sweep_path(name), overrides, source=source)


def flag_overrides(cmd, names) -> list[str]:
    """The overrides of a command's flags: ``name=value`` for each of its fields ``names``
    (each a parameter of its sweep, by the same name) that is not at its default. A
    flag's default is the shipped sweep's value, left as it is.

    Args:
      cmd: the command (a dataclass).
      names: the fields to apply.

    Returns:
      The overrides, in the order of ``names``.
    """
    defaults = {f.name: f.default for f in dataclasses.fields(cmd)}
    return [
        format_override(name, getattr(cmd, name))
        for name in names
        if getattr(cmd, name) != defaults[name]
    ]


def write_rows_csv(rows: list[dict], path: Path) -> Path:
    """Rows (dicts with the same keys) as CSV, written atomically."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        for r in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    tmp.replace(path)
    return path


def run_and_report(
    sweep: Sweep,
    *,
    outputs: list[OutputPath],
    store: Path | None,
    out: Path,
    workers: int | None = None,
    progress: bool = True,
    command: str | None = None,
) -> tuple[str, dict, list[Path]]:
    """Run ``sweep`` into ``store`` (a temporary one if None), then write its report into
    ``out``, once the command's ``outputs`` (those two) pass the preflight. Returns (the
    report's Markdown, the sweep's summary, the files written)."""
    from biris.experiments.runner import run_sweep
    from biris.experiments.store import Store
    from biris.report import build_report

    preflight(outputs)  # every output checked before any work
    with tempfile.TemporaryDirectory(prefix="biris-") as tmp:
        path = Path(tmp) / "store.db" if store is None else store
        with Store(path) as st:
            outcome = run_sweep(sweep, st, workers=workers, progress=progress)
        if outcome.failed:
            where = "" if store is None else f"; store: {store} (re-run to retry them)"
            raise CommandFailed(outcome.summary() + where)
        written = build_report(
            path, out, sweeps=[sweep.name], title=f"biris: {sweep.name}", command=command
        )
    summary = _read_summary(out)
    return (out / "report.md").read_text(), summary.get(sweep.name, {}), written


def _read_summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())
