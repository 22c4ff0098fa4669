"""The ``alpha-fit`` layout: the one BIRIS alpha that fits the paper's BIRIS columns of
Table 1, a fit made after seeing the results (``biris.gridworld.alpha_fit``), and the
BIRIS columns at that alpha beside the paper's. Table 1 itself keeps alpha = 0.1."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biris._format import count
from biris._plotting import new_figure, save_png
from biris.experiments.sweep import file_slug
from biris.gridworld.alpha_fit import FLOOR, GRID, fit_alpha
from biris.gridworld.table1 import TASK_LABELS
from biris.report.document import Block, Figure, Para, Table
from biris.report.layout import Layout, SectionData, SweepInfo, register_layout
from biris.report.minigrid import table1_cells

_SETS = {"all": "IS and WIS", "is": "IS", "wis": "WIS"}
_METHOD = {"is": "PG+IS+BIRIS", "wis": "PG+WIS+BIRIS"}


@dataclass(frozen=True)
class AlphaFitData(SectionData):
    """An alpha-fit sweep's section.

    Attributes:
      seeds: the seeds per cell (0 before every cell of the paper is done).
      cells: the (task, m) cells.
      alphas: the swept BIRIS alphas (> 0).
      fits: per estimator set ("all", "is", "wis"), ``fit_alpha``'s fit.
      figures: per cell and estimator, the paper's figure and ours at the fits.
      grid: the alphas of the fit's grid.
      curve: per estimator set, the loss over the grid.
      improvement: per estimator, the mean true improvement over the cells at alpha 0,
        at the smallest swept alpha and at the overall fit.
    """

    seeds: int = 0
    cells: int = 0
    alphas: tuple[float, ...] = ()
    fits: dict | None = None
    figures: tuple[dict, ...] = ()
    grid: tuple[float, ...] = ()
    curve: dict | None = None
    improvement: dict | None = None

    @property
    def fitted(self) -> dict | None:
        """The overall fit (IS and WIS together); None before the sweep is done."""
        return None if not self.fits else self.fits["all"]

    def reproduces_size(self) -> bool:
        """Whether one alpha reproduces the size of the paper's BIRIS figures: at the
        overall fit, the paper's figure lies inside our 95% CI in at least half of them
        (C5's rule for the size).

        Returns:
          True or False (False before the sweep is done).
        """
        f = self.fitted
        return bool(f) and f["inside"] >= f["figures"] / 2

    def c5_sentence(self) -> str:
        """What the fit adds to C5: whether one alpha gives the size of the paper's
        reduction, and at which cost in true improvement.

        Returns:
          One sentence (no final period); empty before the sweep is done.
        """
        f = self.fitted
        if not f:
            return ""
        imp, a0 = self.improvement, self.alphas[0]
        cost = ", ".join(
            f"PG+{e.upper()}+BIRIS {imp[e]['fit']:.4f} (alpha {a0:g}: {imp[e]['smallest']:.4f}, "
            f"PG+{e.upper()}: {imp[e]['alpha0']:.4f})"
            for e in ("is", "wis")
        )
        where = (
            f"alpha = {f['alpha']:.3f} [{f['alpha_lo']:.3f}, {f['alpha_hi']:.3f}] (fitted "
            f"after seeing the results, sweep {self.sweep.name})"
        )
        inside = (
            f"the paper's BIRIS figure lies inside our 95% CI in {f['inside']}/{f['figures']} "
            f"({f['inside_at_smallest']} at alpha {a0:g} by the same bootstrap)"
        )
        rule = "C5's rule for the size (the paper's figure inside our CI in at least half)"
        if self.reproduces_size():
            return (
                f"One alpha gives the size of the paper's reduction by {rule}: at {where} "
                f"{inside}, at a mean true improvement of {cost}"
            )
        return (
            f"No single alpha in [{self.alphas[0]:g}, {self.alphas[-1]:g}] gives the size of "
            f"the paper's reduction by {rule}: at the best fit in log ratio, {where}, "
            f"{inside}; mean true improvement there {cost}"
        )

    def summary(self) -> dict:
        """The fits, the figures and the loss curves.

        Returns:
          ``alpha_fit``; none before the sweep is done.
        """
        if not self.fits:
            return {}
        return {
            "alpha_fit": {
                "alphas": list(self.alphas),
                "floor": FLOOR,
                "fits": self.fits,
                "improvement": self.improvement,
                "figures": list(self.figures),
                "grid": list(self.grid),
                "curve": self.curve,
            }
        }

    def place(self) -> tuple:
        """After the Table 1 sections.

        Returns:
          The sort key.
        """
        return (0, (1,))


def _improvement(figures) -> dict:
    """Per estimator, the mean true improvement over the cells at alpha 0, 0.1, the fit."""
    out = {}
    for est in _METHOD:
        mine = [r for r in figures if r["estimator"] == est]
        out[est] = {
            k: float(np.mean([r[f"improvement_{col}"] for r in mine]))
            for k, col in (("alpha0", "alpha0"), ("smallest", "smallest"), ("fit", "all"))
        }
    return out


def _fits_table(data: AlphaFitData) -> list[dict]:
    rows = []
    for name, f in data.fits.items():
        rows.append(
            {
                "estimators": _SETS[name],
                "paper figures": f["figures"],
                "fitted alpha [95% CI]": f"{f['alpha']:.3f} [{f['alpha_lo']:.3f}, "
                f"{f['alpha_hi']:.3f}]",
                "at an end of the range": f["at_edge"],
                "loss at the fit": f["loss"],
                f"loss at {data.alphas[0]:g}": f["loss_at_smallest"],
                "paper inside our CI at the fit": f["inside"],
                f"paper inside our CI at {data.alphas[0]:g}": f["inside_at_smallest"],
            }
        )
    return rows


def _paper_layout(figures, col: str) -> tuple[list[dict], set]:
    """The BIRIS rows of Table 1 at one fit: "ours (paper)" per task, in bold where the
    paper's figure lies inside our CI."""
    tasks = [t for t in TASK_LABELS.values() if any(r["task"] == t for r in figures)]
    by_key = {(r["task"], r["m"], r["estimator"]): r for r in figures}
    out, bold = [], set()
    for m in sorted({r["m"] for r in figures}):
        for est, method in _METHOD.items():
            row = {"m": m, "method": method}
            for t in tasks:
                r = by_key.get((t, m, est))
                row[t] = "" if r is None else f"{r[f'ours_{col}']:.2f} ({r['paper']:.2f})"
                if r is not None and r[f"inside_{col}"]:
                    bold.add((len(out), t))
            out.append(row)
    return out, bold


def _ci(r: dict, col: str) -> str:
    return f"{r[f'ours_{col}']:.3f} [{r[f'ours_{col}_lo']:.3f}, {r[f'ours_{col}_hi']:.3f}]"


def _details(data: AlphaFitData) -> list[dict]:
    a0, fit = data.alphas[0], data.fits["all"]["alpha"]
    return [
        {
            "task": r["task"],
            "m": r["m"],
            "method": _METHOD[r["estimator"]],
            "paper": r["paper"],
            f"ours at {a0:g} [CI]": _ci(r, "smallest"),
            f"ours at {fit:.3f} [CI]": _ci(r, "all"),
            "ours at its estimator's fit [CI]": _ci(r, r["estimator"]),
            "improvement at 0": r["improvement_alpha0"],
            f"at {a0:g}": r["improvement_smallest"],
            f"at {fit:.3f}": r["improvement_all"],
        }
        for r in data.figures
    ]


def fit_plot(data: AlphaFitData, path) -> None:
    """Left: the loss over alpha per estimator set, the fits marked. Right: our figure
    over the paper's against alpha, one line per paper figure (log scale).

    Args:
      data: the section's data.
      path: the PNG file to write.
    """
    fig, axes = new_figure(1, 2, figsize=(11.0, 4.2))
    ax = axes[0][0]
    for k, (name, loss) in enumerate(data.curve.items()):
        ax.plot(data.grid, loss, color=f"C{k}", label=_SETS[name])
        ax.axvline(data.fits[name]["alpha"], color=f"C{k}", linestyle=":", linewidth=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("BIRIS alpha", fontsize=8)
    ax.set_ylabel("sum of squared log ratios", fontsize=8)
    ax.legend(fontsize=7)
    ax = axes[0][1]
    cols = ("smallest", "all")
    xs = [data.alphas[0], data.fits["all"]["alpha"]]
    for r in data.figures:
        ys = [max(r[f"ours_{c}"], FLOOR) / r["paper"] for c in cols]
        ax.plot(xs, ys, "o-", color="C0" if r["estimator"] == "is" else "C1", alpha=0.5, ms=3)
    ax.axhline(1.0, color="grey", linewidth=0.6)
    ax.set_xticks(xs, [f"{x:.3g}" for x in xs])
    ax.set_yscale("log")
    ax.set_xlabel("BIRIS alpha (0.1 and the overall fit)", fontsize=8)
    ax.set_ylabel("ours / paper (blue IS, orange WIS)", fontsize=8)
    for a in axes[0]:
        a.tick_params(labelsize=7)
    fig.tight_layout()
    save_png(fig, path)


def fitted_data(sweep: SweepInfo, cells) -> AlphaFitData:
    """The section's data of the alpha fitted to ``cells`` (``fit_alpha``, ``sweep.reps``
    resamples).

    Args:
      sweep: the sweep.
      cells: its (task, m) cells, every one done.

    Returns:
      The ``AlphaFitData``.
    """
    fit = fit_alpha(cells, reps=sweep.reps)
    return AlphaFitData(
        sweep,
        seeds=len(cells[0].seeds),
        cells=len(cells),
        alphas=tuple(fit["alphas"]),
        fits=fit["fits"],
        figures=tuple(fit["figures"]),
        grid=tuple(fit["grid"]),
        curve=fit["curve"],
        improvement=_improvement(fit["figures"]),
    )


class AlphaFitLayout(Layout):
    """The alpha that fits the paper's BIRIS columns (``layout = "alpha-fit"``)."""

    name = "alpha-fit"

    def compute(self, store, jobs, sweep: SweepInfo) -> AlphaFitData:
        """The fits, once every cell of the sweep is done.

        Args:
          store: the results store.
          jobs: the sweep's jobs.
          sweep: the sweep.

        Returns:
          The section's data (no fit while a job is not done).
        """
        cells = table1_cells(store, jobs)
        if not cells or any(j["status"] != "done" for j in jobs):
            return AlphaFitData(sweep)
        return fitted_data(sweep, cells)

    def render(self, data: AlphaFitData, figs: Path) -> list[Block]:
        """The fits, the BIRIS columns at the overall fit, every figure, the plot.

        Args:
          data: the section's data.
          figs: the folder for the plot.

        Returns:
          The blocks.
        """
        if not data.fits:
            return [Para("No fit until every job of the sweep is done.")]
        path = figs / f"{file_slug(data.sweep.name)}_alpha_fit.png"
        fit_plot(data, path)
        f = data.fitted
        layout, bold = _paper_layout(data.figures, "all")
        imp = data.improvement
        cost = "; ".join(
            f"PG+{e.upper()} {imp[e]['alpha0']:.4f}, +BIRIS at {data.alphas[0]:g} "
            f"{imp[e]['smallest']:.4f}, at {f['alpha']:.3f} {imp[e]['fit']:.4f}"
            for e in _METHOD
        )
        alphas = ", ".join(f"{a:g}" for a in data.alphas)
        return [
            Para(
                "**A fit made after seeing the results** (Table 1 keeps alpha = 0.1). "
                f"{data.cells} cells, {count(data.seeds, 'seed')} per cell, BIRIS at alpha in "
                f"{{{alphas}}}. The fitted alpha minimises the sum over the paper's "
                "PG+IS+BIRIS and PG+WIS+BIRIS figures of log(ours / paper)^2, ours read "
                f"between the swept alphas linearly in log alpha ({GRID} alphas evenly spaced "
                f"in log alpha); a figure of ours at or below {FLOOR:g} counts as {FLOOR:g} "
                "(the paper's table prints two decimals). 95% CIs: percentile bootstrap "
                f"over the seeds ({data.sweep.reps} resamples; a seed's runs in every cell "
                "resampled together), the fit made again in each resample. "
                + data.c5_sentence()
                + "."
            ),
            Table(_fits_table(data), digits=3),
            Para(
                "The counts inside our CI come from this bootstrap (joint over the cells); "
                "at 0.1 they can differ by one or two from the Table 1 section's, whose CIs "
                "are each cell's own (9999 resamples). The fitted alpha is chosen on the "
                "same seeds whose CIs it is judged by."
            ),
            Para(
                f"Table 1's BIRIS rows at alpha = {f['alpha']:.3f}, ours (paper); in bold "
                "where the paper's figure lies inside our 95% CI:"
            ),
            Table(layout, bold),
            Para(f"Mean true improvement J(trained) - J(pi_hat) over the cells: {cost}."),
            Para(
                "Every figure, with its 95% CI at 0.1, at the overall fit and at its estimator's:"
            ),
            Table(_details(data), digits=4),
            Figure(
                path,
                "Left: the loss over alpha (dotted: the fits). Right: our relative reuse "
                "bias over the paper's at alpha 0.1 and at the overall fit, one line per "
                "paper figure.",
            ),
        ]


register_layout(AlphaFitLayout())
