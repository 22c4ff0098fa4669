"""The ``remedies`` layout: every remedy for the reuse bias side by side on exact returns.

Per task and estimator, each family of recipes (BIRIS over alpha, fewer steps, a smaller
lr, and every registered family a sweep's ``remedies`` name: PPO's clip, a KL penalty,
truncated weights, sample splitting, cross-fitting) is a frontier in the (true
improvement, relative reuse bias) plane. Each BIRIS point is compared with each other
family's frontier at its true improvement, by the paired bootstrap over the seeds of
``biris.gridworld.tradeoff`` (``matched_verdicts``); the table at BIRIS alpha = 0.1 reads
every frontier at that point's improvement.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from biris._format import count
from biris._plotting import new_figure, save_png
from biris.experiments.sweep import file_slug
from biris.gridworld.methods import get_family
from biris.gridworld.tradeoff import FAMILY_VERDICTS, frontier_points, matched_verdicts
from biris.report.document import Block, Figure, Para, Table
from biris.report.layout import Layout, SectionData, SweepInfo, register_layout
from biris.report.minigrid import table1_cells

AT_ALPHA = 0.1
"""The BIRIS alpha (the public script's default, Table 1's) at whose true improvement
every family's frontier is read in the section's second table."""
_DIFF = "|BIRIS| - |family|"
_REF = "rel. bias (family, same improvement)"
_BIRIS_WORDS = {
    "base": "plain PG on the whole buffer at the base lr and steps (alpha = 0)",
    "BIRIS (alpha)": "PG with the BIRIS penalty alpha * mean_i |1 - w_i|",
    "fewer steps": "plain PG, fewer gradient steps at the base lr",
    "smaller lr": "plain PG, a smaller Adam learning rate at the base steps",
}


@dataclass(frozen=True)
class FamilyCount:
    """The verdicts of every BIRIS point against one family's frontier.

    Attributes:
      family: the family ("fewer steps", "ppo-clip", ...).
      wins: the points where BIRIS has the lower |bias| (CI of d below 0).
      losses: those where the family has (CI above 0).
      unclear: those whose CI spans 0.
      outside: those outside the family's range of true improvement.
    """

    family: str
    wins: int
    losses: int
    unclear: int
    outside: int

    @property
    def comparable(self) -> int:
        """The points inside the family's range: ``wins + losses + unclear``."""
        return self.wins + self.losses + self.unclear


@dataclass(frozen=True)
class RemediesData(SectionData):
    """A remedies sweep's section.

    Attributes:
      m: the buffer size (0 before a job is done).
      seeds: the seeds per recipe.
      lr: the base recipe's Adam learning rate.
      steps: the base recipe's gradient steps.
      tasks: the tasks' short labels, in the paper's order.
      points: one row per (task, recipe) (``frontier_points``): the frontiers, with CIs.
      verdicts: one row per (BIRIS point, family) (``matched_verdicts``).
      counts: the verdicts counted per family.
      at_alpha: per task and estimator, every family's relative bias at the true
        improvement of BIRIS at ``AT_ALPHA``.
    """

    m: int = 0
    seeds: int = 0
    lr: float = 0.0
    steps: int = 0
    tasks: tuple[str, ...] = ()
    points: tuple[dict, ...] = ()
    verdicts: tuple[dict, ...] = ()
    counts: tuple[FamilyCount, ...] = ()
    at_alpha: tuple[dict, ...] = ()

    def count(self, family: str) -> FamilyCount | None:
        """The verdicts against one family.

        Args:
          family: the family's name ("ppo-clip").

        Returns:
          Its counts, None where the sweep has no recipe of it.
        """
        return next((c for c in self.counts if c.family == family), None)

    def summary(self) -> dict:
        """The counts per family, the verdicts, the table at alpha 0.1 and the frontiers.

        Returns:
          ``remedies``; none before a job is done.
        """
        if not self.points:
            return {}
        counts = [
            {"family": c.family, "comparable": c.comparable}
            | dict(zip(FAMILY_VERDICTS, (c.wins, c.losses, c.unclear, c.outside)))
            for c in self.counts
        ]
        return {
            "remedies": {
                "counts": counts,
                "at_alpha": AT_ALPHA,
                "at_alpha_rows": list(self.at_alpha),
                "verdicts": list(self.verdicts),
                "points": list(self.points),
            }
        }

    def place(self) -> tuple:
        """After the trade-off of BIRIS against fewer or smaller steps.

        Returns:
          The sort key.
        """
        return (1, (1,))


def _counts(verdicts) -> tuple[FamilyCount, ...]:
    out = []
    for fam in dict.fromkeys(r["family"] for r in verdicts):
        mine = [r["verdict"] for r in verdicts if r["family"] == fam]
        out.append(FamilyCount(fam, *(mine.count(v) for v in FAMILY_VERDICTS)))
    return tuple(out)


def _at_alpha(verdicts, families) -> tuple[dict, ...]:
    """Per task and estimator: BIRIS at AT_ALPHA and each family's bias at its improvement."""
    rows: dict[tuple, dict] = {}
    for r in verdicts:
        if r["alpha"] != AT_ALPHA:
            continue
        row = rows.setdefault(
            (r["task"], r["estimator"]),
            {
                "task": r["task"],
                "estimator": r["estimator"],
                "improvement": r["improvement"],
                f"BIRIS a={AT_ALPHA:g}": r["rel. bias (BIRIS)"],
            },
        )
        row[r["family"]] = r[_REF]
    return tuple(rows[k] | {f: rows[k].get(f, float("nan")) for f in families} for k in rows)


def _ci(r: dict, key: str, digits: int) -> str:
    return f"{r[key]:.{digits}f} [{r[key + '_lo']:.{digits}f}, {r[key + '_hi']:.{digits}f}]"


def _recipes(fam: str, mine: list[dict]) -> str:
    """A family's recipes in words: "alpha in 0.01, 0.1", "steps=1, steps=2", "-"."""
    if fam in ("fewer steps", "smaller lr"):
        return ", ".join(r["method"].split(" ", 1)[-1] for r in mine)
    coef = "alpha" if fam == "BIRIS (alpha)" else "" if fam == "base" else get_family(fam).coef
    return f"{coef} in " + ", ".join(f"{r['coef']:g}" for r in mine) if coef else "-"


def _families_table(data: RemediesData) -> list[dict]:
    """One row per family: its recipes and what it is."""
    rows = []
    for fam in dict.fromkeys(r["family"] for r in data.points):
        mine = [r for r in data.points if r["family"] == fam and r["task"] == data.tasks[0]]
        mine = [r for r in mine if r["estimator"] == mine[0]["estimator"]]
        what = _BIRIS_WORDS.get(fam) or get_family(fam).description
        rows.append({"family": fam, "recipes": _recipes(fam, mine), "what": what})
    return rows


def _shown_verdicts(verdicts) -> list[dict]:
    """The comparable verdicts as shown: the difference with its CI in one column."""
    return [
        {k: v for k, v in r.items() if k not in (_DIFF, "ci_low", "ci_high")}
        | {f"{_DIFF} [95% CI]": f"{r[_DIFF]:.3f} [{r['ci_low']:.3f}, {r['ci_high']:.3f}]"}
        for r in verdicts
        if r["verdict"] != FAMILY_VERDICTS[3]
    ]


def _points_table(points) -> list[dict]:
    return [
        {
            "task": r["task"],
            "estimator": r["estimator"],
            "family": r["family"],
            "method": r["method"],
            "rel. bias [95% CI]": _ci(r, "rel_bias", 3),
            "improvement [95% CI]": _ci(r, "improvement", 4),
            "improvement - base [95% CI]": _ci(r, "vs_base", 4),
        }
        for r in points
    ]


_STYLES = {
    "BIRIS (alpha)": "o-",
    "fewer steps": "s--",
    "smaller lr": "^:",
    "split": "D",
    "cross-fit": "P",
}


def frontier_plot(points, path) -> None:
    """Relative reuse bias against true improvement, every family with its 95% CIs on
    both axes, one panel per task (columns) and estimator (rows).

    Args:
      points: ``frontier_points`` rows.
      path: the PNG file to write.
    """
    tasks = list(dict.fromkeys(r["task"] for r in points))
    fams = [f for f in dict.fromkeys(r["family"] for r in points) if f != "base"]
    fig, axes = new_figure(2, len(tasks), figsize=(3.6 * len(tasks), 6.4))
    for j, task in enumerate(tasks):
        for i, est in enumerate(("is", "wis")):
            ax = axes[i][j]
            mine = [r for r in points if r["task"] == task and r["estimator"] == est]
            base = [r for r in mine if r["family"] == "base"]
            for k, fam in enumerate(fams):
                pts = sorted(
                    [r for r in mine if r["family"] == fam] + base,
                    key=lambda r: r["improvement"],
                )
                xs = [r["improvement"] for r in pts]
                ys = [r["rel_bias"] for r in pts]
                xerr = [[x - r["improvement_lo"] for x, r in zip(xs, pts)]]
                xerr.append([r["improvement_hi"] - x for x, r in zip(xs, pts)])
                yerr = [[y - r["rel_bias_lo"] for y, r in zip(ys, pts)]]
                yerr.append([r["rel_bias_hi"] - y for y, r in zip(ys, pts)])
                style = _STYLES.get(fam, "x-.")
                ax.errorbar(
                    xs,
                    ys,
                    xerr=xerr,
                    yerr=yerr,
                    fmt=style,
                    color=f"C{k}",
                    markersize=4,
                    linewidth=1,
                    elinewidth=0.6,
                    capsize=1.5,
                    label=fam,
                )
            ax.axhline(0.0, color="grey", linewidth=0.5)
            ax.set_title(f"{task}, PG+{est.upper()}", fontsize=9)
            ax.set_xlabel("true improvement J(pi) - J(pi_hat)", fontsize=8)
            ax.set_ylabel("relative reuse bias", fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0][0].legend(fontsize=6)
    fig.tight_layout()
    save_png(fig, path)


class RemediesLayout(Layout):
    """Every remedy's frontier and its paired verdicts against BIRIS (``layout = "remedies"``)."""

    name = "remedies"

    def compute(self, store, jobs, sweep: SweepInfo) -> RemediesData:
        """Every recipe's figures with CIs, and each BIRIS point against each family.

        Args:
          store: the results store.
          jobs: the sweep's jobs.
          sweep: the sweep.

        Returns:
          The section's data (no points before a job is done).
        """
        cells = table1_cells(store, jobs)
        if not cells:
            return RemediesData(sweep)
        points = frontier_points(cells, reps=sweep.reps)
        verdicts = matched_verdicts(cells, reps=sweep.reps)
        counts = _counts(verdicts)
        base = next(mt for mt in cells[0].methods if mt.family == "biris" and mt.alpha == 0.0)
        return RemediesData(
            sweep,
            m=cells[0].m,
            seeds=len(cells[0].seeds),
            lr=base.lr,
            steps=base.steps,
            tasks=tuple(dict.fromkeys(r["task"] for r in points)),
            points=tuple(points),
            verdicts=tuple(verdicts),
            counts=counts,
            at_alpha=_at_alpha(verdicts, [c.family for c in counts]),
        )

    def render(self, data: RemediesData, figs: Path) -> list[Block]:
        """The families, the counts of verdicts, the table at alpha 0.1, the frontiers,
        the comparable verdicts and every recipe's figures with CIs.

        Args:
          data: the section's data.
          figs: the folder for the plot.

        Returns:
          The blocks.
        """
        if not data.points:
            return [Para("No finished jobs yet.")]
        path = figs / f"{file_slug(data.sweep.name)}_frontiers.png"
        frontier_plot(list(data.points), path)
        counts = [
            {"family": c.family, "comparable points": c.comparable}
            | dict(zip(FAMILY_VERDICTS, (c.wins, c.losses, c.unclear, c.outside)))
            for c in data.counts
        ]
        return [
            Para(
                f"{len(data.tasks)} tasks, m = {data.m}, {count(data.seeds, 'seed')}, base "
                f"recipe Adam lr {data.lr:g}, {data.steps} steps; every recipe of a task "
                "shares the seeds' networks and buffers. Relative reuse bias (mean J_hat - "
                "mean J) / mean J, J_hat by the recipe's estimator on the trajectories that "
                "judge it (the held-out half for split and cross-fit); true improvement "
                "J(trained) - J(pi_hat). Cross-fit's two policies (each trained on one half, "
                "judged on the other) count as one recipe: its J_hat is the mean of their "
                "two estimates and its truth the mean of their exact J."
            ),
            Table(_families_table(data)),
            Para(
                "Each BIRIS point (alpha > 0) against each family's frontier (its recipes "
                "and the base recipe, linearly between them) at the BIRIS point's true "
                f"improvement: d = |bias(BIRIS)| - |bias(family)|, paired bootstrap over the "
                f"seeds ({data.sweep.reps} resamples, 95%). Verdicts per family:"
            ),
            Table(counts),
            Para(
                f"Each family's relative reuse bias at the true improvement of BIRIS at alpha "
                f"= {AT_ALPHA:g} (nan: outside the family's range):"
            ),
            Table(list(data.at_alpha)),
            Figure(
                path,
                "Relative reuse bias against true improvement, every family through the "
                "base recipe, 95% CIs on both axes (top: IS, bottom: WIS).",
            ),
            Para(
                "The comparable points (inside the family's range of true improvement). A "
                "verdict needs 97.5% of all resamples on one side, and a resample in which "
                "the point falls outside the family's range counts for neither; in range is "
                "the share inside it, and the CI of d is over those: a point near an end of "
                "the range can have a CI clear of 0 and no clear difference."
            ),
            Table(_shown_verdicts(data.verdicts)),
            Para(
                "Every recipe with 95% percentile-bootstrap CIs over the seeds (improvement "
                "- base: paired, against plain PG at the base lr and steps):"
            ),
            Table(_points_table(data.points)),
        ]


register_layout(RemediesLayout())
