"""A report's section as a plugin: a layout computes a sweep's section as data, then renders it.

A layout is a small registered object with a name. ``compute(store, jobs, sweep)`` reads
the store and computes every number of the section: a ``SectionData``, plain numbers and
tables (what ``summary.json`` holds and what the claims of ``biris.report.claim`` judge).
``render(data, figs)`` lays that data out as the document's blocks and draws its figures.
The report looks a sweep's ``layout`` up here by name and never names one: the built-in
layouts (``biris.report.layouts``, imported by ``biris.report.build``) register themselves
as a user's own does, with ``register_layout``. A name nobody registered gets the default
layout.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from biris.errors import InputError
from biris.experiments.store import Store
from biris.report.document import Block

OTHER_PLACE = (99, ())
"""``SectionData.place`` of a section that is none of the paper's: after them, in the
store's order."""


@dataclass(frozen=True)
class SweepInfo:
    """What a layout is told of the sweep it lays out.

    Attributes:
      name: the sweep's name (its figures' files are named after it).
      spec: the sweep as the store holds it: its file, expanded, after ``--set`` overrides.
      counts: how many of its jobs are in each status ("done", "failed", "pending",
        "running", each there, 0 where no job has it).
      reps: bootstrap resamples for every CI of the section.
    """

    name: str
    spec: dict
    counts: dict[str, int]
    reps: int


@dataclass(frozen=True)
class SectionData:
    """A sweep's section as data: what a layout computes, renders and the claims judge.

    A layout subclasses it with the section's numbers and tables as fields.

    Attributes:
      sweep: the sweep the section lays out.
    """

    sweep: SweepInfo

    def summary(self) -> dict:
        """The section's entries in the report's ``summary.json``.

        Returns:
          JSON-ready entries (plain numbers, strings, lists, dicts); none by default.
        """
        return {}

    def place(self) -> tuple:
        """Where the section goes in the report: sections sort by this key, then by the
        store's order.

        Returns:
          A (rank, tuple) key; ``OTHER_PLACE`` (after the paper's sections) by default.
        """
        return OTHER_PLACE


class Layout:
    """How a sweep's section is laid out: subclass it, set ``name`` and register an
    instance with ``register_layout``.

    Attributes:
      name: the ``layout`` a sweep names (``layout = "..."`` in its file).
    """

    name: str = ""

    def compute(self, store: Store, jobs: list[dict], sweep: SweepInfo) -> SectionData:
        """The section's numbers and tables, read from the store.

        Args:
          store: the results store.
          jobs: the sweep's jobs (``Store.jobs(sweep.name)``), of every status.
          sweep: the sweep.

        Returns:
          The section's data, with ``sweep`` as its ``sweep``.
        """
        raise NotImplementedError

    def render(self, data: SectionData, figs: Path) -> list[Block]:
        """The section's blocks (after its heading and job counts, which the report writes).

        Args:
          data: what ``compute`` returned.
          figs: the folder for the section's figures (PNG files named after the sweep).

        Returns:
          The blocks, in reading order.
        """
        raise NotImplementedError


_LAYOUTS: dict[str, Layout] = {}
_DEFAULT: list[Layout] = []  # the layout of a name nobody registered


def register_layout(layout: Layout, *, default: bool = False) -> Layout:
    """Make ``layout`` the one for sweeps that name ``layout.name``.

    Args:
      layout: the layout; one registered before under the same name is replaced.
      default: also the layout of every name nobody registered.

    Returns:
      ``layout``, so that a module can keep it.
    """
    if not isinstance(layout, Layout) or not isinstance(layout.name, str) or not layout.name:
        raise InputError(f"layout must be a Layout with a name, got {layout!r}")
    _LAYOUTS[layout.name] = layout
    if default:
        _DEFAULT[:] = [layout]
    return layout


def get_layout(name: str) -> Layout:
    """The layout registered under ``name``, else the default one.

    Args:
      name: a sweep's ``layout``.

    Returns:
      The layout.
    """
    if name not in _LAYOUTS and not _DEFAULT:
        raise InputError(f"no layout {name!r} is registered, and no default one")
    return _LAYOUTS.get(name) or _DEFAULT[0]


def layout_names() -> tuple[str, ...]:
    """The names of every registered layout.

    Returns:
      The names, in the order they were first registered.
    """
    return tuple(_LAYOUTS)
