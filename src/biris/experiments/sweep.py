"""Sweep files: a TOML table that expands into a flat list of jobs.

A sweep names an experiment ``kind`` (see ``biris.experiments.kinds``) and the values of
that kind's parameters::

    name = "table2"             # the sweep's name in the store and the report
    kind = "mujoco"             # which experiment every job runs
    layout = "table2"           # how `biris report` shows it (see LAYOUTS)
    seeds = 10                  # seeds 0..9 (or an explicit list, e.g. [3, 4, 5])
    seed_group = 1              # seeds per job (trained together in one process)

    [fixed]                     # parameters shared by every job
    steps = 1_000_000

    [grid]                      # the Cartesian product of these lists
    env = ["Ant-v5", "HalfCheetah-v5"]

    [[variant]]                 # optional: named settings crossed with the grid
    label = "sac"
    algo = "sac"

Jobs are seed group x grid point x variant, seed groups outermost (the order they run
in), so that a sweep cut short holds whole seed groups of every cell. A job's id is a
hash of its kind, its full parameter set (defaults filled in), its seeds and the kind's
code version, so the same job in two sweeps, or in a re-run, is one row of the store (the
kind enters the hash by its ``hashed_name`` where it has one: a renamed kind's jobs keep
their ids).
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

from biris._checks import check_fits, check_real
from biris.errors import InputError
from biris.experiments.kinds import Kind, current_name, get_kind
from biris.experiments.overrides import apply_overrides

LAYOUTS = (
    "table1",
    "tradeoff",
    "remedies",
    "alpha-fit",
    "grad-steps",
    "table2",
    "ablation",
    "curves",
    "plain",
)
"""The report layouts a sweep may ask for (``layout = ...``), one report section each."""
RUN_KEYS = ("checkpoint_root", "cpus_per_job", "gpus_per_job")
"""Where and with what a sweep runs, not what its jobs compute (no part of a job's id);
the command line's --checkpoint-root, --cpus-per-job and --gpus-per-job win over them."""
TOP_KEYS = (
    "name",
    "kind",
    "layout",
    "description",
    "seeds",
    "seed_group",
    "fixed",
    "grid",
    "variant",
    *RUN_KEYS,
)
"""The keys a sweep file may hold at its top level; any other is refused."""


def did_you_mean(word: str, choices) -> str:
    """A hint naming the choice nearest a mistyped word, for an error message.

    Args:
      word: what was given.
      choices: what is allowed.

    Returns:
      ``" (did you mean 'x'?)"``, or ``""`` when no choice is near.
    """
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


NAME_CHARS = "A-Za-z0-9._-"
"""The characters of a sweep's name, as a regular-expression class: ``A-Za-z0-9._-``."""
_NAME = re.compile(f"[{NAME_CHARS}]{{1,100}}")


def check_sweep_name(name, source: str = "<sweep>") -> str:
    """A sweep's name: it names files (figures of the report), so it is 1-100 of the
    characters ``A-Z a-z 0-9 . _ -``, not starting with a dot.

    Args:
      name: the candidate.
      source: names the sweep file in errors.

    Returns:
      The name.
    """
    if not isinstance(name, str) or not _NAME.fullmatch(name) or name.startswith("."):
        raise InputError(
            f"{source}: the sweep name must be 1 to 100 of the characters A-Z a-z 0-9 . _ - "
            f"(not starting with '.'), got {name!r}"
        )
    return name


def file_slug(name: str) -> str:
    """``name`` as a safe file-name stem.

    Itself where it is a valid sweep name, else its unsafe characters replaced and a hash
    of it appended (names stay apart).

    Args:
      name: a sweep's name.

    Returns:
      The stem.
    """
    if isinstance(name, str) and _NAME.fullmatch(name) and not name.startswith("."):
        return name
    safe = re.sub(f"[^{NAME_CHARS}]", "_", str(name))[:60].lstrip(".") or "sweep"
    return f"{safe}-{hashlib.sha256(str(name).encode()).hexdigest()[:10]}"


def _unknown(what: str, key: str, allowed) -> InputError:
    allowed = sorted(allowed)
    return InputError(
        f"unknown {what} {key!r}{did_you_mean(key, allowed)}; allowed: {', '.join(allowed)}"
    )


@dataclass(frozen=True)
class Job:
    """One unit of work: a kind, its parameters (defaults filled in) and a seed group.

    Its id hashes ``hashed_kind`` in place of ``kind`` where that is given (the kind's
    ``hashed_name``, e.g. a renamed kind's former name).
    """

    kind: str
    params: dict
    seeds: tuple[int, ...]
    label: str = ""
    version: str = ""
    hashed_kind: str = ""
    job_id: str = field(init=False)

    def __post_init__(self):
        kind = self.hashed_kind or self.kind
        object.__setattr__(self, "job_id", job_hash(kind, self.params, self.seeds, self.version))

    def to_json(self) -> dict:
        """The job as the store and a worker take it (its id is derived from it, with
        ``hashed_kind``).

        Returns:
          ``{"kind", "label", "params", "seeds", "version"}``.
        """
        return {
            "kind": self.kind,
            "label": self.label,
            "params": self.params,
            "seeds": list(self.seeds),
            "version": self.version,
        }


def canonical_json(obj) -> str:
    """JSON with sorted keys and no spaces: one text per value, whatever the dict order.

    Args:
      obj: a JSON-able value.

    Returns:
      The text.
    """
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def job_hash(kind: str, params: dict, seeds, version: str) -> str:
    """A job's id: the first 20 hex digits of the SHA-256 of its canonical JSON.

    The same kind, parameters, seeds and version always give the same id, so a store
    recognises a job it has already done.

    Args:
      kind: the kind's name.
      params: the normalised parameters.
      seeds: the seed group.
      version: the kind's version.

    Returns:
      The id.
    """
    text = canonical_json({"kind": kind, "params": params, "seeds": list(seeds), "v": version})
    return hashlib.sha256(text.encode()).hexdigest()[:20]


@dataclass(frozen=True)
class Sweep:
    """An expanded sweep: its name, kind, report layout, description, jobs, the spec it was
    expanded from (stored with it), and where and with what it runs.
    """

    name: str
    kind: str
    layout: str
    description: str
    jobs: tuple[Job, ...]
    spec: dict  # the expanded TOML (after --set overrides), stored with the sweep
    checkpoint_root: str | None = None
    cpus_per_job: float | None = None
    gpus_per_job: float | None = None


def load_spec(path: str | Path) -> dict:
    """A sweep file's TOML, parsed; refused (``InputError``) where it is not a file of
    UTF-8 TOML, naming the file (and the line).

    Args:
      path: the sweep file.

    Returns:
      the parsed table.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"sweep file {str(path)!r} is a folder, not a sweep file (TOML)")
    if not path.is_file():
        raise InputError(f"sweep file {str(path)!r} does not exist")
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise InputError(
            f"sweep file {str(path)!r} is not UTF-8 text (byte 0x{data[err.start]:02x} on line "
            f"{line}); a sweep file is TOML, which is UTF-8"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        msg = str(err)
        if "(at end of document)" in msg:  # tomllib gives no position there: say where
            lines = text.splitlines() or [""]
            where = f"line {len(lines)}, column {len(lines[-1]) + 1}, the end of the document"
            msg = msg.replace("at end of document", f"at {where}")
        raise InputError(f"{path}: malformed TOML: {msg}") from None


JOB_BYTES = 2000
"""Memory of one job while a sweep is expanded and run, about: its parameters, seeds and
id, its store row and the runner's bookkeeping. Every seed is in some job."""


def _seed_list(value) -> list[int]:
    if isinstance(value, bool):
        raise InputError(f"seeds must be a count or a list of seeds, got {value!r}")
    if isinstance(value, int):
        if value < 1:
            raise InputError(f"seeds must be >= 1, got {value}")
        check_fits("seeds", value, JOB_BYTES, "the jobs of the seeds")  # before the list
        return list(range(value))
    if (
        isinstance(value, list)
        and value
        and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value)
    ):
        if len(set(value)) != len(value):
            raise InputError(f"seeds must not repeat, got {value}")
        return list(value)
    raise InputError(f"seeds must be a count >= 1 or a list of seeds >= 0, got {value!r}")


def expand(spec: dict, source: str = "<sweep>") -> Sweep:
    """Check a parsed sweep and expand it into jobs.

    Every job is normalised by its kind here, before any runs.

    Args:
      spec: the parsed sweep (after overrides).
      source: names the sweep in errors.

    Returns:
      The ``Sweep``.

    Raises:
      InputError: naming the problem (a ``ValueError``).
    """
    for key in spec:
        if key not in TOP_KEYS:
            raise _unknown(f"key in {source}:", key, TOP_KEYS)
    name = check_sweep_name(spec.get("name"), source)
    kind_name = spec.get("kind")
    try:
        kind: Kind = get_kind(kind_name)
    except ValueError as err:
        raise InputError(f"{source}: {err}") from None
    kind_name = current_name(kind_name)  # a former name of a built-in kind: its name now
    layout = spec.get("layout", "plain")
    if layout not in LAYOUTS:
        raise InputError(f"{source}: layout must be one of {LAYOUTS}, got {layout!r}")
    seeds = _seed_list(spec.get("seeds", 1))
    group = spec.get("seed_group", 1)
    if isinstance(group, bool) or not isinstance(group, int) or group < 1:
        raise InputError(f"{source}: seed_group must be an integer >= 1, got {group!r}")
    fixed = spec.get("fixed", {})
    grid = spec.get("grid", {})
    variants = spec.get("variant", [{}])
    if not isinstance(fixed, dict) or not isinstance(grid, dict):
        raise InputError(f"{source}: [fixed] and [grid] must be tables")
    if not isinstance(variants, list) or not all(isinstance(v, dict) for v in variants):
        raise InputError(f"{source}: variant must be an array of tables ([[variant]])")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise InputError(f"{source}: grid.{key} must be a non-empty list, got {values!r}")
    allowed = kind.param_names()
    for where, table in [("fixed", fixed), ("grid", grid)] + [
        (f"variant {i + 1}", {k: v for k, v in v.items() if k != "label"})
        for i, v in enumerate(variants)
    ]:
        for key in table:
            if key in ("seed", "seeds"):
                raise InputError(f"{source}: {where} sets {key!r}; give seeds at the top level")
            if key not in allowed:
                raise _unknown(
                    f"parameter of kind {kind_name!r} in {source} ({where}):", key, allowed
                )
    _check_job_count(len(seeds), group, grid, variants)  # before the grid is walked
    groups = [tuple(seeds[i : i + group]) for i in range(0, len(seeds), group)]
    for g in groups:
        kind.check_seeds(g)
    cells = []  # (params, label) of every grid point x variant
    axes = list(grid)
    for point in itertools.product(*(grid[a] for a in axes)):
        for variant in variants:
            params = {**fixed, **dict(zip(axes, point))}
            params.update({k: v for k, v in variant.items() if k != "label"})
            params = kind.normalise(params)  # defaults filled, every value checked
            cells.append((params, variant.get("label") or kind.label(params)))
    # seed groups outermost: a sweep cut short holds whole seed groups of every cell
    jobs, seen = [], set()
    for g in groups:
        for params, label in cells:
            job = Job(kind_name, params, g, label, kind.version, kind.hashed_name)
            if job.job_id not in seen:
                seen.add(job.job_id)
                jobs.append(job)
    stored = {**spec, "seeds": seeds, "seed_group": group, "layout": layout}
    return Sweep(
        name,
        kind_name,
        layout,
        spec.get("description", ""),
        tuple(jobs),
        stored,
        **_run_settings(spec, source),
    )


def _check_job_count(n_seeds: int, group: int, grid: dict, variants: list) -> None:
    """The jobs of a sweep (seed groups x grid points x variants) must fit in memory."""
    cells = math.prod(len(values) for values in grid.values()) * len(variants)
    jobs = -(-n_seeds // group) * cells
    check_fits(
        "the number of jobs",
        jobs,
        JOB_BYTES,
        f"the sweep ({-(-n_seeds // group)} seed groups x {cells} grid points and variants)",
        advice="give fewer seeds, grid values or variants, or a larger seed_group",
    )


def check_resource(name: str, value) -> float | None:
    """A job's share of CPUs (> 0) or GPUs (>= 0) as Ray takes it.

    Args:
      name: ``"cpus_per_job"`` or ``"gpus_per_job"``.
      value: a fraction up to 1 or a whole number, or None.

    Returns:
      The value as a float, or None.
    """
    if value is None:
        return None
    gpus = name == "gpus_per_job"
    value = check_real(name, value, low=0.0, high=math.inf, low_open=not gpus, high_open=True)
    if value > 1 and value != int(value):
        raise InputError(f"{name} must be a fraction in (0, 1] or a whole number, got {value:g}")
    return value


def _run_settings(spec: dict, source: str) -> dict:
    root = spec.get("checkpoint_root")
    if root is not None and (not isinstance(root, str) or not root):
        raise InputError(f"{source}: checkpoint_root must be a folder or a URI, got {root!r}")
    out = {"checkpoint_root": root}
    for key in ("cpus_per_job", "gpus_per_job"):
        value = spec.get(key)
        try:
            out[key] = check_resource(key, value)
        except ValueError as err:
            raise InputError(f"{source}: {err}") from None
    return out


def load_sweep(
    path: str | Path, overrides: list[str] | None = None, source: str | None = None
) -> Sweep:
    """A sweep file, with ``--set`` overrides.

    The stored spec lists the overrides under ``"set"``, so that a report can say the
    store holds the file as overridden (e.g. one task of two).

    Args:
      path: the TOML file.
      overrides: ``key=value`` strings, or None.
      source: names the sweep in errors (default: ``path``).

    Returns:
      The expanded ``Sweep``.
    """
    spec = apply_overrides(load_spec(path), overrides or [])
    sweep = expand(spec, source=str(path) if source is None else source)
    if overrides:
        sweep = replace(sweep, spec={**sweep.spec, "set": list(overrides)})
    return sweep
