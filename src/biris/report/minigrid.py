"""The MiniGrid sections of a report: Table 1 (``table1``), the trade-off against the
simpler remedies (``tradeoff``) and the bias over gradient steps (``grad-steps``)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from biris._format import count
from biris.experiments.kinds import TABLE1_METRICS, Table1Kind
from biris.experiments.store import Store
from biris.experiments.sweep import file_slug
from biris.gridworld.cell import CellResult
from biris.gridworld.table1 import (
    TASK_LABELS,
    box_plots,
    paper_layout,
    seed_set_rows,
    summarise,
)
from biris.gridworld.tradeoff import (
    VERDICTS,
    grad_steps_plot,
    grad_steps_table,
    paired_verdicts,
    tradeoff_plot,
    tradeoff_rows,
)
from biris.report.aggregates import finite, rliable_pairs, stack_runs
from biris.report.common import group_jobs, value_of
from biris.report.document import Block, Figure, Heading, Para, Table


def table1_cells(store: Store, jobs: list[dict], checkpoint: int | None = None):
    """CellResults rebuilt from the stored per-run metrics (seed groups merged); with
    ``checkpoint``, the cells of a checkpointed job after that many steps."""
    kind = Table1Kind()
    cells = []
    for group in group_jobs(jobs).values():
        params = group[0]["params"]
        methods = kind.methods(params)
        values: dict[tuple[str, int], dict[str, float]] = defaultdict(dict)
        for j in group:
            for r in store.metrics(j["job_id"]):
                values[(r["variant"], r["seed"])][r["name"]] = value_of(r["value"])
        seeds = sorted({s for _, s in values})
        tag = "" if checkpoint is None else f"@{checkpoint}"
        arr = {
            name: np.array([[values[(mt.name + tag, s)][name] for s in seeds] for mt in methods])
            for name in TABLE1_METRICS
        }
        cells.append(
            CellResult(
                task=params["task"],
                m=params["m"],
                seeds=tuple(seeds),
                methods=methods,
                delta=params["delta"],
                j=arr["j"],
                j_hat=arr["j_hat"],
                j_hat_is=arr["j_hat_is"],
                j_hat_wis=arr["j_hat_wis"],
                p_goal=arr["p_goal"],
                eps1=arr["eps1"],
                eps2=arr["eps2"],
                ess=arr["ess"],
                j_behavior=arr["j_behavior"][0],
                buffer_return=arr["buffer_return"][0],
            )
        )
    order = list(TASK_LABELS)
    cells.sort(key=lambda c: (order.index(c.task) if c.task in order else len(order), c.task, c.m))
    return cells


def table1_section(store, sweep, jobs, figs: Path, reps: int) -> tuple[list[Block], dict]:
    cells = table1_cells(store, jobs)
    if not cells:
        return [Para("No finished jobs yet.")], {}
    rows = [r for c in cells for r in summarise(c)]
    layout, bold = paper_layout(rows)
    p = cells[0]
    n_seeds = sorted({len(c.seeds) for c in cells})
    methods = [mt.name for mt in p.methods]
    blocks: list[Block] = [
        Para(
            f"{len({c.task for c in cells})} tasks x {len({c.m for c in cells})} buffer sizes x "
            f"{len(methods)} methods, {count(n_seeds, 'seed')} per cell; BIRIS alpha "
            f"{p.methods[-1].alpha:g}, Adam lr {p.methods[0].lr:g}, {p.methods[0].steps} "
            f"steps, delta {p.delta:g}. Relative reuse bias (mean J_hat - mean J) / mean J, "
            "ours (paper); lowest |bias| of each column in bold."
        ),
        Table(layout, bold),
        Heading("Per cell", 3),
        Para(
            "95% paired-bootstrap CIs; improvement = J(trained) - J(pi_hat); coverage = "
            "fraction of runs with |J_hat_IS - J| <= Theorem 4's bound."
        ),
        Table(
            [
                {
                    "task": r["task"],
                    "m": r["m"],
                    "method": r["method"],
                    "rel. bias [CI]": f"{r['rel_bias']:.2f} [{r['rel_bias_lo']:.2f}, "
                    f"{r['rel_bias_hi']:.2f}]",
                    "mean of ratios": r["rel_bias_mean_of_ratios"],
                    "J": r["mean_j"],
                    "J_hat": r["mean_j_hat"],
                    "improvement [CI]": f"{r['improvement']:.4f} [{r['improvement_lo']:.4f}, "
                    f"{r['improvement_hi']:.4f}]",
                    "eps2": r["mean_eps2"],
                    "coverage": r["bound_coverage"],
                }
                for r in rows
            ],
            digits=3,
        ),
    ]
    spread_blocks, spread = _seed_set_blocks(cells, jobs)
    blocks += spread_blocks
    box = figs / f"{file_slug(sweep)}_boxplots.png"
    box_plots(cells, box)
    blocks.append(
        Figure(
            box,
            "J (blue) and J_hat (green) per method and cell; whiskers min to "
            "max, box quartiles, green plus the mean.",
        )
    )
    fig1b = [c for c in cells if c.task == "MiniGrid-Empty-8x8-v0" and c.m == 30]
    if fig1b:
        path = figs / f"{file_slug(sweep)}_fig1b.png"
        box_plots(fig1b, path)
        blocks.append(Figure(path, "Figure 1(b): MiniGrid-Empty-8x8, m = 30."))
    pairs_err, pairs_imp = {}, {}
    for base in ("PG+IS", "PG+WIS"):
        if base not in methods or base + "+BIRIS" not in methods:
            continue
        i, k = methods.index(base), methods.index(base + "+BIRIS")
        err = [[-np.abs(c.j_hat[x] - c.j[x]) for c in cells] for x in (k, i)]
        imp = [[c.improvement[x] for c in cells] for x in (k, i)]
        pairs_err[f"{base}+BIRIS vs {base}"] = tuple(finite(stack_runs(e), -1e300) for e in err)
        pairs_imp[f"{base}+BIRIS vs {base}"] = tuple(stack_runs(e) for e in imp)
    aggregates = {}
    if pairs_err:
        rows_p = []
        for (label, p_err, lo_e, hi_e), (_, p_imp, lo_i, hi_i) in zip(
            rliable_pairs(pairs_err, reps, 0), rliable_pairs(pairs_imp, reps, 1)
        ):
            rows_p.append(
                {
                    "comparison": label,
                    "P(smaller abs reuse error) [95% CI]": f"{p_err:.3f} [{lo_e:.3f}, {hi_e:.3f}]",
                    "P(larger true improvement) [95% CI]": f"{p_imp:.3f} [{lo_i:.3f}, {hi_i:.3f}]",
                }
            )
            aggregates[label] = {
                "p_smaller_error": p_err,
                "p_smaller_error_ci": [lo_e, hi_e],
                "p_larger_improvement": p_imp,
                "p_larger_improvement_ci": [lo_i, hi_i],
            }
        blocks += [
            Heading("rliable aggregates", 3),
            Para(
                f"Probability of improvement (Agarwal et al. 2021) of X+BIRIS over X, the "
                f"{len(cells)} (task, m) cells as tasks, per-run scores -|J_hat - J| and "
                f"J(trained) - J(pi_hat); stratified-bootstrap 95% CIs ({reps} resamples). "
                "0.5 = no difference."
            ),
            Table(rows_p),
        ]
    out = {"table1_rows": rows, "aggregates": aggregates}
    if spread:
        out["seed_sets"] = spread
    return blocks, out


def _seed_set_blocks(cells, jobs) -> tuple[list[Block], list[dict]]:
    """Where every cell ran in two or more seed groups (jobs): each figure per group."""
    sets: dict[tuple, list] = {}
    for group in group_jobs(jobs).values():
        p = group[0]["params"]
        sets[(p["task"], p["m"])] = sorted((tuple(j["seeds"]) for j in group), key=min)
    if not cells or any(len(sets.get((c.task, c.m), ())) < 2 for c in cells):
        return [], []
    rows = [r for c in cells for r in seed_set_rows(c, sets[(c.task, c.m)])]
    names = sorted({len(sets[(c.task, c.m)]) for c in cells})
    sizes = sorted({len(x) for c in cells for x in sets[(c.task, c.m)]})
    lines = []
    for label, pick in (
        ("PG+IS and PG+WIS", lambda me: "BIRIS" not in me),
        ("PG+IS+BIRIS and PG+WIS+BIRIS", lambda me: "BIRIS" in me),
    ):
        mine = [r for r in rows if r["method"] != "J(pi_hat)" and pick(r["method"])]
        spreads = [r["spread"] for r in mine if np.isfinite(r["spread"])]
        rel = [
            r["spread"] / abs(r["all"]) for r in mine if np.isfinite(r["spread"]) and r["all"] != 0
        ]
        judged = [r["paper within range"] for r in mine if r["paper within range"] is not None]
        if spreads:
            lines.append(
                f"{label}: the figure moves between groups by a median of "
                f"{np.median(spreads):.3f} ({100 * np.median(rel):.0f}% of its all-seed "
                f"value), at most {max(spreads):.3f}; the paper's figure lies within the "
                f"groups' range in {sum(judged)}/{len(judged)} (cell, method) pairs."
            )
    blocks: list[Block] = [
        Heading("Between seed groups", 3),
        Para(
            f"The same cells over {count(names, 'disjoint seed group')} of "
            f"{count(sizes, 'seed')}: the relative reuse bias of each group, of all seeds, "
            "and the spread (largest minus smallest group). A figure that one group gives "
            "and another does not is a property of the seeds, not of the method. The row "
            "J(pi_hat) is the behaviour policy's mean exact return per group, the figure's "
            "denominator. " + " ".join(lines)
        ),
        Table(rows, digits=3),
    ]
    return blocks, rows


def tradeoff_section(store, sweep, jobs, figs: Path, reps: int) -> tuple[list[Block], dict]:
    cells = table1_cells(store, jobs)
    if not cells:
        return [Para("No finished jobs yet.")], {}
    rows = tradeoff_rows(cells)
    table = paired_verdicts(cells, reps=reps)
    counts = {v: sum(r["verdict"] == v for r in table) for v in VERDICTS}
    comparable = len(table) - counts[VERDICTS[3]]
    point_wins = sum(r["|BIRIS| - |remedies|"] < 0 for r in table)  # NaN compares False
    shown = [
        {k: v for k, v in r.items() if k not in ("|BIRIS| - |remedies|", "ci_low", "ci_high")}
        | {
            "|BIRIS| - |remedies| [95% CI]": (
                "-"
                if r["verdict"] == VERDICTS[3]
                else f"{r['|BIRIS| - |remedies|']:.3f} [{r['ci_low']:.3f}, {r['ci_high']:.3f}]"
            )
        }
        for r in table
    ]
    chosen = []
    for task, est in dict.fromkeys((r["task"], r["estimator"]) for r in rows):
        pts = [
            r
            for r in rows
            if r["task"] == task
            and r["estimator"] == est
            and r["family"] in ("base", "BIRIS (alpha)")
        ]
        best = min(pts, key=lambda r: abs(r["rel_bias"]))
        base = next(r for r in pts if r["family"] == "base")
        chosen.append(
            {
                "task": task,
                "estimator": est,
                "alpha": best["alpha"],
                "rel. bias": best["rel_bias"],
                "improvement": best["improvement"],
                "rel. bias at alpha 0": base["rel_bias"],
                "improvement at alpha 0": base["improvement"],
            }
        )
    path = figs / f"{file_slug(sweep)}_tradeoff.png"
    tradeoff_plot(rows, path)
    c = cells[0]
    blocks = [
        Para(
            f"m = {c.m}, {count(len(c.seeds), 'seed')}; every recipe of a task shares the seeds' "
            "networks and buffers. A BIRIS point is compared with the remedies without "
            "BIRIS (fewer steps, smaller lr) at the same true improvement J(trained) - "
            "J(pi_hat), by a paired bootstrap over the seeds of d = |bias(BIRIS)| - "
            f"|bias(remedies)| ({reps} resamples, 95%). Of {comparable} comparable points, "
            f"**BIRIS is lower in {counts[VERDICTS[0]]}, the remedies in "
            f"{counts[VERDICTS[1]]}, and {counts[VERDICTS[2]]} show no clear difference** "
            f"(on point estimates alone BIRIS would be lower in {point_wins})."
        ),
        Table(shown),
        Para(
            "The alpha with the smallest |bias| per task and estimator (chosen by "
            "outcome, declared as such), against the base recipe (alpha 0):"
        ),
        Table(chosen, digits=4),
        Figure(
            path,
            "Relative reuse bias against true improvement: BIRIS over alpha, "
            "fewer steps, smaller lr (top: IS, bottom: WIS).",
        ),
    ]
    return blocks, {
        "tradeoff": {
            "wins": counts[VERDICTS[0]],
            "losses": counts[VERDICTS[1]],
            "unclear": counts[VERDICTS[2]],
            "comparable": comparable,
            "point_wins": point_wins,
            "verdicts": table,
            "chosen_alpha": chosen,
        }
    }


def grad_steps_section(store, sweep, jobs, figs: Path) -> tuple[list[Block], dict]:
    done = [j for j in jobs if j["status"] == "done"]
    if not done:
        return [Para("No finished jobs yet.")], {}
    checkpoints = sorted({n for j in done for n in j["params"].get("checkpoints") or []})
    rows, seeds = [], set()
    for n in checkpoints:
        for cell in table1_cells(store, done, checkpoint=n):
            seeds.add(len(cell.seeds))
            for r in summarise(cell, confidence=None):  # the table shows no CIs
                rows.append(r | {"steps": n})
    rows.sort(key=lambda r: (r["task"], r["method"], r["steps"]))
    path = figs / f"{file_slug(sweep)}_grad_steps.png"
    grad_steps_plot(rows, path)
    p = done[0]["params"]
    blocks = [
        Para(
            f"m = {p['m']}, {count(sorted(seeds), 'seed')}, Adam lr {p['lr']:g}, "
            f"BIRIS alpha {p['alpha']:g}: the same training runs evaluated after "
            f"{', '.join(map(str, checkpoints))} steps."
        ),
        Table(grad_steps_table(rows)),
        Figure(
            path, "Relative reuse bias (top) and true improvement (bottom) over gradient steps."
        ),
    ]
    return blocks, {"grad_steps": grad_steps_table(rows)}
