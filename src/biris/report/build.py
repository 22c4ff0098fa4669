"""``biris report``: tables, figures and rliable aggregates read from a results store.

The report opens with a table of contents and the paper's claims (one row per claim, at
its largest budget, then the smaller budgets), then gives every sweep of the store a
section in the paper's order: Table 1, the trade-off, gradient steps, Table 2 by budget
(largest first), the clip and alpha ablations, then every other sweep. A section is laid
out by the layout its sweep names (``biris.report.layout``), registered by name; the
built-in ones (``biris.report.layouts``):

- ``table1``: Table 1 in the paper's layout (ours (paper), lowest |bias| in bold), the
  per-cell details with CIs, the box plots (Fig. 1(b) and the appendix) and rliable's
  probability that X+BIRIS has a smaller |reuse error| (and a larger true improvement)
  than X, cells as tasks, with stratified-bootstrap CIs.
- ``table2``: Table 2 (max over the evaluations after the warm-up of the across-seed mean
  return, std at that evaluation; the paper's 1M-step figure beside it), learning curves
  with std bands (Fig. 2), the reuse error curves, SAC and TD3 against Tianshou's published learning
  curve at the same number of gradient updates, the IQM of scores normalised by the
  paper's SAC figure and the probability of improvement of X+BIRIS (and X+PER) over X.
- ``ablation``: one row per value of the swept parameter, with curves.
- ``curves``: any task's training runs (a user's own sweep, ``biris train --store``):
  curves with std bands, best return with CIs, rliable's P(X > Y) between its variants.
- ``plain``: the mean of every metric.

The sections live by concern: ``report.layouts`` (one module per layout, computing its
section as data then rendering it), ``report.minigrid`` and ``report.mujoco`` (what the
layouts of each domain read), ``report.aggregates`` (rliable), ``report.claims`` (the
paper's claims, rules of ``report.claim``), and ``biris.published`` (the paper's and
Tianshou's numbers); this module puts them together and names no layout.

The source is a store file or a CSV export of one (``biris export``), so the committed
export in ``docs/results/store`` regenerates every figure of the claims, MiniGrid and
MuJoCo sections of ``docs/results.md``.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np

import biris.report.claims  # noqa: F401  (the built-in claims register themselves)
import biris.report.layouts  # noqa: F401  (the built-in layouts register themselves)
from biris import __version__
from biris._format import count
from biris._provenance import short_revision
from biris.agents.result import diverged_records, diverged_text
from biris.errors import InputError
from biris.experiments.store import Store
from biris.report.claim import claims_by_budget, claims_table, judge_claims
from biris.report.document import (
    Block,
    Contents,
    Heading,
    Para,
    Table,
    anchor,
    to_html,
    to_markdown,
)
from biris.report.layout import SectionData, SweepInfo, get_layout

REPORT_FILES = ("report.md", "report.html")
"""The files a report is read from (beside summary.json and figures/)."""


def open_source(source: str | Path) -> Store:
    """A store file, or a folder holding a CSV export of one (read into memory).

    Args:
      source: the store file or the export folder.

    Returns:
      The store, read-only.
    """
    p = Path(source)
    if p.is_dir():  # every row, the manifest and the store checked
        return Store.from_export(p)
    if not p.is_file():
        raise InputError(f"{str(p)!r} is neither a store file nor an export folder")
    store = Store(p, create=False, readonly=True)
    try:
        store.check()
    except BaseException:
        store.close()
        raise
    return store


def _job_name(j: dict) -> str:
    """A job as the report names it: "sac on HalfCheetah-v5 seeds [3]"."""
    env = f" on {j['params']['env']}" if "env" in j["params"] else ""
    return f"{j['label']}{env} seeds {j['seeds']}"


def _claims_blocks(rows: list[dict], smaller: list[dict], titles: dict[str, str]) -> list[Block]:
    """The claims section: one row per claim (its largest budget), links to the sections
    (``titles``: sweep name -> heading) that judged them, then the smaller budgets."""
    links: list[tuple[list[str], str]] = []  # consecutive claims of one sweep share a link
    for r in rows:
        if r["sweep"] not in titles:
            continue
        key = r["claim"].split()[0]
        if links and links[-1][1] == r["sweep"]:
            links[-1][0].append(key)
        else:
            links.append(([key], r["sweep"]))
    shown = _table_cells(rows)
    blocks: list[Block] = [
        Heading("The paper's claims (C1-C11)"),
        Para(
            "Each claim judged from the sweeps below, by the rules of `biris.report.claims` "
            "(stated in each row). MuJoCo claims are judged with rliable's probability of "
            "improvement and its CI. Each verdict is that of the claim's largest budget "
            "(most steps, then most seeds, then most tasks); the sweeps of its smaller "
            "budgets are named in the last column and judged in the table after this one."
        ),
        Table(shown, bold={(i, "verdict") for i in range(len(shown))}),
        *_details_blocks(rows),
    ]
    if links:
        blocks.append(
            Para(
                "Where each verdict comes from: "
                + "; ".join(
                    f"{keys[0] if len(keys) == 1 else keys[0] + '-' + keys[-1]} "
                    f"[`{name}`](#{anchor(titles[name])})"
                    for keys, name in links
                )
                + "."
            )
        )
    if smaller:
        blocks += [
            Heading("The claims at smaller budgets", 3),
            Para("The same rules at every smaller budget judged, largest first."),
            Table(_table_cells(smaller)),
            *_details_blocks(smaller),
        ]
    return blocks


def _table_cells(rows: list[dict]) -> list[dict]:
    """The claims rows as their table shows them: without the sweep and the details."""
    return [{k: v for k, v in r.items() if k not in ("sweep", "details")} for r in rows]


def _details_blocks(rows: list[dict]) -> list[Block]:
    """A paragraph per row with further figures than its evidence cell holds."""
    return [
        Para(f"{r['claim'].split()[0]} ({r['budget']}), further figures: {r['details']}.")
        for r in rows
        if r.get("details")
    ]


def _sweep_para(spec: dict, jobs: list[dict], counts: dict) -> Para:
    """The sweep's description, how it was registered, its jobs by status and its code."""
    desc = spec.get("description", "")
    sets = spec.get("set", [])
    if sets:  # the store holds the file as overridden, which its description may not say
        desc += (
            (" " if desc else "")
            + "Registered with "
            + ", ".join(f"`--set {s}`" for s in sets)
            + " over the sweep file."
        )
    n_div = sum(1 for j in jobs if j["status"] == "done" and j["info"].get("diverged"))
    revs = sorted({short_revision(j["git_revision"]) for j in jobs if j.get("git_revision")})
    return Para(
        (desc + " " if desc else "")
        + f"{count(len(jobs), 'job')}: {counts['done']} done"
        + (f" ({n_div} diverged)" if n_div else "")
        + f", {counts['failed']} failed, "
        f"{counts['pending'] + counts['running']} not finished. Code: "
        + (", ".join(f"`{r}`" for r in revs) if revs else "unknown revision")
        + "."
    )


def _left_out_blocks(jobs: list[dict]) -> list[Block]:
    """The runs that diverged and the jobs that failed, each named with why."""
    blocks: list[Block] = []
    diverged = [j for j in jobs if j["status"] == "done" and j["info"].get("diverged")]
    if diverged:
        blocks.append(
            Para(
                "Diverged runs (counted with their evaluations before it): "
                + "; ".join(
                    f"{_job_name(j)}: {diverged_text(d)}"
                    for j in diverged
                    for d in diverged_records(j["info"], j["seeds"])
                )
            )
        )
    failed = [j for j in jobs if j["status"] == "failed"]
    if failed:
        blocks.append(
            Para(
                "Failed jobs: "
                + "; ".join(f"{_job_name(j)}: {(j['error'] or '').splitlines()[0]}" for j in failed)
            )
        )
    return blocks


def _held_sweeps(store: Store, sweeps: list[str] | None) -> list[dict]:
    """The store's sweeps, or those named in ``sweeps`` (each must be held)."""
    held = store.sweeps()
    if not held:
        raise InputError("the store holds no sweep; run `biris sweep FILE --store ...` first")
    if sweeps is not None:
        missing = sorted(set(sweeps) - {sw["sweep"] for sw in held})
        if missing:
            raise InputError(f"the store holds no sweep {missing[0]!r}")
        held = [sw for sw in held if sw["sweep"] in sweeps]
    return held


def _section(store: Store, sw: dict, figs: Path, reps: int) -> tuple[SectionData, list[Block]]:
    """One sweep's section: its data, computed by its layout, and its blocks."""
    name, layout = sw["sweep"], get_layout(sw["layout"])
    jobs = store.jobs(name)
    counts: dict[str, int] = defaultdict(int)
    for j in jobs:
        counts[j["status"]] += 1
    for status in ("done", "failed", "pending", "running"):
        counts.setdefault(status, 0)
    data = layout.compute(store, jobs, SweepInfo(name, sw["spec"], dict(counts), reps))
    head = [Heading(f"Sweep `{name}` ({sw['layout']})"), _sweep_para(sw["spec"], jobs, counts)]
    return data, head + layout.render(data, figs) + _left_out_blocks(jobs)


def build_blocks(
    store: Store, figs: Path, reps: int = 2000, sweeps: list[str] | None = None
) -> tuple[list[Block], dict]:
    """The report's blocks and its summary.

    The claims come first, then the sweeps in the order their sections place themselves
    (``SectionData.place``: the paper's order), then the store's.

    Args:
      store: the results store.
      figs: the folder for the figures.
      reps: bootstrap resamples for every CI.
      sweeps: only these sweeps of the store (and only the claims judged from them);
        None: every sweep.

    Returns:
      The blocks, and the summary: per sweep its layout, job counts and section data,
      then the claims (``claims``, ``claims_by_budget``) where any was judged.
    """
    sections: list[tuple[tuple, list[Block]]] = []
    datas: list[SectionData] = []
    titles: dict[str, str] = {}
    summary: dict = {}
    for sw in _held_sweeps(store, sweeps):
        data, blocks = _section(store, sw, figs, reps)
        sections.append(((*data.place(), len(sections)), blocks))
        datas.append(data)
        titles[sw["sweep"]] = blocks[0].text
        summary[sw["sweep"]] = {
            "layout": sw["layout"],
            "counts": data.sweep.counts,
            **data.summary(),
        }
    judged = judge_claims(datas)
    rows, smaller = claims_table(judged), claims_by_budget(judged)
    if sweeps is not None:
        rows = [r for r in rows if "not run" not in r["verdict"]]
    out: list[Block] = []
    if rows:
        out += _claims_blocks(rows, smaller, titles)
        summary["claims"] = rows
        summary["claims_by_budget"] = smaller
    for _, blocks in sorted(sections, key=lambda s: s[0]):
        out += blocks
    return out, summary


def build_report(
    source: str | Path,
    out_dir: str | Path,
    *,
    reps: int = 2000,
    title: str = "biris results report",
    sweeps: list[str] | None = None,
    command: str | None = None,
) -> list[Path]:
    """Write report.md, report.html, summary.json and figures/*.png into ``out_dir``.

    Everything is built in a temporary folder first, so a failure leaves the previous
    report untouched rather than half replaced, and no folder it made.

    Args:
      source: a store file, or a folder holding a CSV export of one.
      out_dir: the report's folder (made if missing).
      reps: bootstrap resamples for every CI (at least 10).
      title: the report's title.
      sweeps: only these sweeps of the store (and the claims judged from them).
      command: the command that made the store, named in the head instead of the store.

    Returns:
      The files written.
    """
    if isinstance(reps, bool) or int(reps) < 10:
        raise InputError(f"reps must be an integer >= 10, got {reps}")
    store = open_source(source)
    out = Path(out_dir)
    made = [d for d in (out, *out.parents) if not d.exists()]  # removed if the report fails
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=out, prefix=".report-") as tmp:
            tmp = Path(tmp)
            blocks, summary = build_blocks(store, tmp / "figures", int(reps), sweeps)
            head: list[Block] = [
                Heading(title, 1),
                Para(
                    f"Generated by biris {__version__} from `{source}` "
                    f"(`biris report {source} --out {out_dir}`)."
                    if command is None
                    else f"Generated by biris {__version__}: `{command}`."
                ),
            ]
            blocks = head + [Contents()] + blocks
            (tmp / "report.md").write_text(to_markdown(blocks, tmp))
            (tmp / "report.html").write_text(to_html(blocks, title))
            (tmp / "summary.json").write_text(json.dumps(summary, indent=1, default=_json))
            written = []
            (out / "figures").mkdir(exist_ok=True)
            for f in sorted((tmp / "figures").glob("*.png")) if (tmp / "figures").exists() else []:
                shutil.move(f, out / "figures" / f.name)
                written.append(out / "figures" / f.name)
            for name in (*REPORT_FILES, "summary.json"):
                (tmp / name).replace(out / name)
                written.append(out / name)
    except BaseException as err:
        if made:
            shutil.rmtree(made[-1], ignore_errors=True)
        if store.damaged(err) is not err:  # a store SQLite cannot read: one line
            raise store.damaged(err) from None
        raise
    finally:
        store.close()
    return written


def _json(o):  # NumPy scalars and arrays in a summary, as JSON
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)
