"""Sweeps, the results store and the runner (local process pool or Ray).

- ``sweep``: TOML sweep files -> flat lists of ``Job`` (kind x parameters x seed group).
- ``kinds``: the plugin API of what a job runs (``Kind``, ``JobResult``, ``get_kind``);
  the built-in kinds live beside their domain (``biris.gridworld.kind``,
  ``biris.agents.kind``) and are found by name, so this package imports no domain.
- ``store``: the SQLite results store (WAL), kill-safe, with CSV/Parquet export.
- ``runner``: ``run_sweep`` on the local or the Ray backend, with a progress line.
"""

import lazy_loader

# imported on first use, so that `biris --help` and argument errors need no JAX
__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "kinds": ["KINDS", "JobResult", "execute", "get_kind"],
        "overrides": ["apply_overrides", "format_override"],
        "runner": ["BACKENDS", "SweepOutcome", "run_sweep"],
        "store": ["Store"],
        "sweep": ["Job", "Sweep", "expand", "load_sweep"],
    },
)
