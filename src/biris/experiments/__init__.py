"""Sweeps, the results store and the runner (local process pool or Ray).

- ``sweep``: TOML sweep files -> flat lists of ``Job`` (kind x parameters x seed group).
- ``kinds``: what a job runs (``table1``, ``mujoco``, ``synthetic``).
- ``store``: the SQLite results store (WAL), kill-safe, with CSV/Parquet export.
- ``runner``: ``run_sweep`` on the local or the Ray backend, with a progress line.
"""

from biris.experiments.kinds import KINDS, JobResult, execute, get_kind
from biris.experiments.runner import BACKENDS, SweepOutcome, run_sweep
from biris.experiments.store import Store
from biris.experiments.sweep import Job, Sweep, apply_overrides, expand, load_sweep

__all__ = [
    "BACKENDS",
    "KINDS",
    "Job",
    "JobResult",
    "Store",
    "Sweep",
    "SweepOutcome",
    "apply_overrides",
    "execute",
    "expand",
    "get_kind",
    "load_sweep",
    "run_sweep",
]
