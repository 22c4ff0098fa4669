"""``biris report``: tables, figures and rliable aggregates read from a results store.

Every sweep in the store gets a section laid out by its ``layout``:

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
- ``plain``: the mean of every metric.

The source is a store file or a CSV export of one (``biris export``), so the committed
export in ``docs/results/store`` regenerates every figure of ``docs/results.md``.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np

from biris import __version__
from biris._format import count
from biris._format import format_mean_std as _pm
from biris.errors import InputError
from biris.experiments.kinds import diverged_records, diverged_text
from biris.experiments.store import Store
from biris.experiments.sweep import canonical_json, file_slug
from biris.report.document import Block, Figure, Heading, Para, Table, to_html, to_markdown

REPORT_FILES = ("report.md", "report.html")


def open_source(source: str | Path) -> Store:
    """A store file, or a folder holding a CSV export of one (read into memory)."""
    p = Path(source)
    if p.is_dir():
        return Store.from_export(p)
    if p.is_file():
        return Store(p, create=False, readonly=True)
    raise InputError(f"{str(p)!r} is neither a store file nor an export folder")


def _values(v):
    return math.nan if v is None else float(v)


def _group_jobs(jobs: list[dict]) -> dict[str, list[dict]]:
    """Done jobs with equal parameters (different seed groups) belong together."""
    groups: dict[str, list[dict]] = {}
    for j in jobs:
        if j["status"] == "done":
            groups.setdefault(canonical_json(j["params"]), []).append(j)
    return groups


# ---- aggregates (rliable) ----------------------------------------------------------


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """P(X > Y) averaged over tasks, ties counting one half: rliable's
    ``metrics.probability_of_improvement`` (the Mann-Whitney U over nx * ny per task),
    computed with one broadcast comparison instead of a scipy call per task, which makes
    its 2000-resample bootstrap over 18 cells take a second rather than a minute."""
    x, y = np.asarray(scores_x)[:, None, :], np.asarray(scores_y)[None, :, :]
    return float(((x > y).mean(axis=(0, 1)) + 0.5 * (x == y).mean(axis=(0, 1))).mean())


def _interval_estimates(scores: dict, func, reps: int, seed: int):
    """rliable's stratified bootstrap (runs resampled within each task), 95% CIs."""
    import warnings

    from rliable import library as rly

    # rliable's StratifiedIndependentBootstrap (the two-sample one, used for the
    # probability of improvement) draws with np.random.choice, ignoring random_state:
    # seed NumPy's global generator for the call, and give the caller's state back.
    saved = np.random.get_state()  # noqa: NPY002
    np.random.seed(seed)  # noqa: NPY002
    try:
        with warnings.catch_warnings():  # arch's notice about RandomState, not ours to fix
            warnings.simplefilter("ignore", FutureWarning)
            return rly.get_interval_estimates(scores, func, reps=reps,
                                              random_state=np.random.RandomState(seed))  # fmt: skip
    finally:
        np.random.set_state(saved)  # noqa: NPY002


def _rliable_pairs(pairs: dict[str, tuple[np.ndarray, np.ndarray]], reps: int, seed: int):
    """{label: (scores_x, scores_y)} -> [(label, P(X > Y), lo, hi)], runs x tasks each."""
    est, ci = _interval_estimates(pairs, probability_of_improvement, reps, seed)
    return [(k, float(est[k]), *map(float, np.ravel(ci[k]))) for k in pairs]


def _rliable_iqm(scores: dict[str, np.ndarray], reps: int, seed: int):
    from rliable import metrics

    def agg(x):
        return np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x)])

    est, ci = _interval_estimates(scores, agg, reps, seed)
    return {k: (est[k], ci[k]) for k in scores}


def _stack_runs(columns: list[np.ndarray]) -> np.ndarray:
    """Tasks' run vectors as a (runs, tasks) matrix, cut to the fewest runs of a task."""
    n = min(len(c) for c in columns)
    return np.stack([np.asarray(c[:n], np.float64) for c in columns], axis=1)


def _finite(x: np.ndarray, fill: float) -> np.ndarray:
    return np.nan_to_num(np.asarray(x, np.float64), nan=fill, posinf=-fill, neginf=fill)


# ---- table1 ------------------------------------------------------------------------


def table1_cells(store: Store, jobs: list[dict], checkpoint: int | None = None):
    """CellResults rebuilt from the stored per-run metrics (seed groups merged); with
    ``checkpoint``, the cells of a checkpointed job after that many steps."""
    from biris.experiments.kinds import TABLE1_METRICS, Table1Kind
    from biris.gridworld.harness import CellResult

    kind = Table1Kind()
    cells = []
    for group in _group_jobs(jobs).values():
        params = group[0]["params"]
        methods = kind.methods(params)
        values: dict[tuple[str, int], dict[str, float]] = defaultdict(dict)
        for j in group:
            for r in store.metrics(j["job_id"]):
                values[(r["variant"], r["seed"])][r["name"]] = _values(r["value"])
        seeds = sorted({s for _, s in values})
        tag = "" if checkpoint is None else f"@{checkpoint}"
        arr = {
            name: np.array([[values[(mt.name + tag, s)][name] for s in seeds] for mt in methods])
            for name in TABLE1_METRICS
        }
        cells.append(
            CellResult(
                task=params["task"], m=params["m"], seeds=tuple(seeds), methods=methods,
                delta=params["delta"], j=arr["j"], j_hat=arr["j_hat"],
                j_hat_is=arr["j_hat_is"], j_hat_wis=arr["j_hat_wis"], p_goal=arr["p_goal"],
                eps1=arr["eps1"], eps2=arr["eps2"], ess=arr["ess"],
                j_behavior=arr["j_behavior"][0], buffer_return=arr["buffer_return"][0],
            )
        )  # fmt: skip
    from biris.gridworld.table1 import TASK_LABELS

    order = list(TASK_LABELS)
    cells.sort(key=lambda c: (order.index(c.task) if c.task in order else len(order), c.task,
                              c.m))  # fmt: skip
    return cells


def _table1_section(store, sweep, jobs, figs: Path, reps: int) -> tuple[list[Block], dict]:
    from biris.gridworld.table1 import box_plots, paper_layout, summarise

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
        ),  # fmt: skip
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
        ),  # fmt: skip
    ]
    box = figs / f"{file_slug(sweep)}_boxplots.png"
    box_plots(cells, box)
    blocks.append(Figure(box, "J (blue) and J_hat (green) per method and cell; whiskers min to "
                              "max, box quartiles, green plus the mean."))  # fmt: skip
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
        pairs_err[f"{base}+BIRIS vs {base}"] = tuple(_finite(_stack_runs(e), -1e300) for e in err)
        pairs_imp[f"{base}+BIRIS vs {base}"] = tuple(_stack_runs(e) for e in imp)
    aggregates = {}
    if pairs_err:
        rows_p = []
        for (label, p_err, lo_e, hi_e), (_, p_imp, lo_i, hi_i) in zip(
            _rliable_pairs(pairs_err, reps, 0), _rliable_pairs(pairs_imp, reps, 1)
        ):
            rows_p.append({"comparison": label,
                           "P(smaller abs reuse error) [95% CI]": f"{p_err:.3f} [{lo_e:.3f}, "
                                                                  f"{hi_e:.3f}]",
                           "P(larger true improvement) [95% CI]": f"{p_imp:.3f} [{lo_i:.3f}, "
                                                                  f"{hi_i:.3f}]"})  # fmt: skip
            aggregates[label] = {"p_smaller_error": p_err, "p_smaller_error_ci": [lo_e, hi_e],
                                 "p_larger_improvement": p_imp,
                                 "p_larger_improvement_ci": [lo_i, hi_i]}  # fmt: skip
        blocks += [
            Heading("rliable aggregates", 3),
            Para(
                f"Probability of improvement (Agarwal et al. 2021) of X+BIRIS over X, the "
                f"{len(cells)} (task, m) cells as tasks, per-run scores -|J_hat - J| and "
                f"J(trained) - J(pi_hat); stratified-bootstrap 95% CIs ({reps} resamples). "
                "0.5 = no difference."
            ),  # fmt: skip
            Table(rows_p),
        ]
    return blocks, {"table1_rows": rows, "aggregates": aggregates}


def _tradeoff_section(store, sweep, jobs, figs: Path) -> tuple[list[Block], dict]:
    from biris.gridworld.tradeoff import tradeoff_plot, tradeoff_rows, verdicts

    cells = table1_cells(store, jobs)
    if not cells:
        return [Para("No finished jobs yet.")], {}
    rows = tradeoff_rows(cells)
    table = verdicts(rows)
    wins = sum(v["verdict"] == "BIRIS lower" for v in table)
    comparable = sum(v["verdict"] != "outside the remedies' range" for v in table)
    chosen = []
    for task, est in dict.fromkeys((r["task"], r["estimator"]) for r in rows):
        pts = [r for r in rows if r["task"] == task and r["estimator"] == est
               and r["family"] in ("base", "BIRIS (alpha)")]  # fmt: skip
        best = min(pts, key=lambda r: abs(r["rel_bias"]))
        base = next(r for r in pts if r["family"] == "base")
        chosen.append({"task": task, "estimator": est, "alpha": best["alpha"],
                       "rel. bias": best["rel_bias"], "improvement": best["improvement"],
                       "rel. bias at alpha 0": base["rel_bias"],
                       "improvement at alpha 0": base["improvement"]})  # fmt: skip
    path = figs / f"{file_slug(sweep)}_tradeoff.png"
    tradeoff_plot(rows, path)
    c = cells[0]
    blocks = [
        Para(
            f"m = {c.m}, {count(len(c.seeds), 'seed')}; every recipe of a task shares the seeds' "
            "networks and buffers. A BIRIS point is compared with the remedies without "
            "BIRIS (fewer steps, smaller lr) at the same true improvement J(trained) - "
            f"J(pi_hat): **BIRIS has the lower |bias| in {wins} of {comparable} comparable "
            "points.**"
        ),  # fmt: skip
        Table(table),
        Para(
            "The alpha with the smallest |bias| per task and estimator (chosen by "
            "outcome, declared as such), against the base recipe (alpha 0):"
        ),  # fmt: skip
        Table(chosen, digits=4),
        Figure(
            path,
            "Relative reuse bias against true improvement: BIRIS over alpha, "
            "fewer steps, smaller lr (top: IS, bottom: WIS).",
        ),  # fmt: skip
    ]
    return blocks, {"tradeoff": {"wins": wins, "comparable": comparable, "verdicts": table,
                                 "chosen_alpha": chosen}}  # fmt: skip


def _grad_steps_section(store, sweep, jobs, figs: Path) -> tuple[list[Block], dict]:
    from biris.gridworld.table1 import summarise
    from biris.gridworld.tradeoff import grad_steps_plot, grad_steps_table

    done = [j for j in jobs if j["status"] == "done"]
    if not done:
        return [Para("No finished jobs yet.")], {}
    checkpoints = sorted({n for j in done for n in j["params"].get("checkpoints") or []})
    rows, seeds = [], set()
    for n in checkpoints:
        for cell in table1_cells(store, done, checkpoint=n):
            seeds.add(len(cell.seeds))
            for r in summarise(cell):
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
        ),  # fmt: skip
    ]
    return blocks, {"grad_steps": grad_steps_table(rows)}


# ---- mujoco (table2, ablation) -----------------------------------------------------


def mujoco_results(store: Store, jobs: list[dict]):
    """(RunResult, label) per parameter group, seeds of its jobs merged. A seed that
    diverged (a NaN loss) has no evaluations after it: NaN there, and its entry of the
    job's ``info`` in the result's ``diverged``; one that diverged before its first
    evaluation is not among the result's seeds (``counted`` False in its entry), and a
    group of only such seeds has no result."""
    from biris.agents.training import EVAL_FIELDS, RunResult
    from biris.experiments.kinds import MujocoKind

    kind = MujocoKind()
    out = []
    for group in _group_jobs(jobs).values():
        params = group[0]["params"]
        per_seed: dict[int, dict[str, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
        wall, diverged = 0.0, []
        for j in group:
            wall += j["wall_s"] or 0.0
            rows = store.curves(j["job_id"])
            reached = {r["seed"] for r in rows}
            diverged += [d | {"counted": bool(reached & set(d["seeds"]))}
                         for d in diverged_records(j["info"], j["seeds"])]  # fmt: skip
            for r in rows:
                per_seed[r["seed"]][r["name"]][r["step"]] = _values(r["value"])
        seeds = sorted(per_seed)
        if not seeds:  # every run diverged before its first evaluation: nothing to show
            continue
        steps = sorted(set.union(*(set(per_seed[s]["return_mean"]) for s in seeds)))
        curves = {
            name: np.array([[per_seed[s][name].get(t, math.nan) for t in steps] for s in seeds])
            for name in EVAL_FIELDS
        }
        cfg = kind.config(params, seeds)
        out.append(
            (
                RunResult(cfg, seeds, steps, curves, wall_s=wall, diverged=diverged),
                group[0]["label"],
            )
        )
    return out


def _published_rows(by: dict) -> list[tuple[dict, dict]]:
    """Ours next to Tianshou's published curve at the largest update count both have:
    (table row, raw values) per (method, task) that has a published curve."""
    from biris.agents.config import TIANSHOU_CURVES

    rows = []
    for (name, env), r in sorted(by.items(), key=lambda x: (x[0][1], x[0][0])):
        curve = TIANSHOU_CURVES.get((name, env))
        if curve is None:
            continue
        warmup = r.config.resolve().warmup
        steps, complete = r.complete()
        done = [t - warmup for t in steps if t - warmup in curve]
        if not done:
            continue
        u = max(done)
        ret = complete[:, steps.index(u + warmup)]
        ours, theirs = (float(ret.mean()), float(ret.std())), curve[u]
        rows.append(({"method": name.upper(), "task": env, "updates": u,
                     "steps (ours)": u + warmup, "ours": _pm(ours, len(r.seeds)),
                     "Tianshou": _pm(theirs),
                     "ours / Tianshou": f"{ours[0] / theirs[0]:.2f}" if theirs[0] > 0 else ""},
                     {"updates": u, "ours": ours, "tianshou": theirs}))  # fmt: skip
    return rows


def _smoothness(r) -> float:
    """Mean over the evaluations after the warm-up that every seed reached of the
    across-seed std of the return (C11)."""
    return float(r.complete()[1].std(axis=0).mean())


DIVERGED_RULE = (
    "A run marked diverged stopped on a NaN or infinite loss; it counts with the "
    "evaluations before that: its seed's best is over the evaluations it reached, the "
    "across-seed figures over the evaluations every seed reached (the runs are listed "
    "below the section)."
)


def _n_diverged(r, counted: bool = True) -> int:
    """Seeds of ``r`` that diverged (counted: those with evaluations before it, which are
    among ``r.seeds``; else those that diverged before their first one, which are not)."""
    return sum(len(d["seeds"]) for d in r.diverged if d.get("counted", True) == counted)


def _diverged_note(r) -> str:
    """The note " (k of n diverged)" for a cell with diverged runs (and how many more
    diverged before their first evaluation), else the empty one."""
    k, m = _n_diverged(r), _n_diverged(r, counted=False)
    parts = [f"{k} of {len(r.seeds)} diverged"] if k else []
    if m:
        parts.append(f"{m} more diverged before {'its' if m == 1 else 'their'} first "
                     "evaluation, not counted")  # fmt: skip
    return f" ({'; '.join(parts)})" if parts else ""


def _table2_section(store, sweep, jobs, figs: Path, reps: int) -> tuple[list[Block], dict]:
    from biris.agents.config import PAPER_TABLE2
    from biris.agents.plots import plot_curves

    results = mujoco_results(store, jobs)
    if not results:
        return [Para("No finished jobs yet.")], {}
    order = ["sac", "sac+per", "sac+biris", "td3", "td3+per", "td3+biris"]
    names = sorted({r.config.name for r, _ in results},
                   key=lambda n: (order.index(n) if n in order else 99, n))  # fmt: skip
    envs = list(dict.fromkeys(r.config.env for r, _ in sorted(
        results, key=lambda x: x[0].config.env)))  # fmt: skip
    by = {(r.config.name, r.config.env): r for r, _ in results}
    budget = sorted({(r.config.steps, len(r.seeds)) for r, _ in results})
    table, bold, best_rows, smooth_rows, data = [], set(), [], [], {}
    best = {e: max(by[(n, e)].table2_figure()[0] for n in names if (n, e) in by) for e in envs}
    for n in names:
        row, brow, srow = {"method": n.upper()}, {"method": n.upper()}, {"method": n.upper()}
        for e in envs:
            r = by.get((n, e))
            paper = PAPER_TABLE2.get((n, e))
            if r is None:
                row[e] = brow[e] = srow[e] = ""
                continue
            fig, k, smooth = r.table2_figure(), len(r.seeds), _smoothness(r)
            row[e] = _pm(fig, k) + (f" ({_pm(paper)})" if paper else "") + _diverged_note(r)
            brow[e] = _pm(r.best_per_seed(), k) + _diverged_note(r)
            srow[e] = smooth if k > 1 else "n/a (1 seed)"
            if fig[0] == best[e]:
                bold.add((len(table), e))
            data[f"{n}|{e}"] = {"table2": fig, "best_per_seed": r.best_per_seed(),
                                "smoothness": smooth, "steps": r.config.steps,
                                "seeds": len(r.seeds), "paper": paper,
                                "diverged": _n_diverged(r),
                                "diverged_early": _n_diverged(r, counted=False)}  # fmt: skip
        table.append(row)
        best_rows.append(brow)
        smooth_rows.append(srow)
    budget_text = "; ".join(f"{s} steps x {count(k, 'seed')}" for s, k in budget)
    blocks: list[Block] = [
        Para(
            f"Budget: {budget_text} per cell (the paper: 1M steps, 10 seeds). Best return "
            "as Tianshou computes it: the maximum over evaluations of the across-seed mean "
            "test return, with the across-seed std at that evaluation; every figure here "
            "counts the evaluations after the random warm-up only (those before it test "
            "the untrained actor, the same for every variant of a seed); in brackets the "
            "paper's 1M-step figure, which a smaller budget is not expected to reach. Best "
            "of each column in bold."
        ),  # fmt: skip
        Table(table, bold),
        Para("Alternative figure: mean ± std over seeds of each seed's best evaluation."),
        Table(best_rows),
        Para(
            "Curve spread (C11): across-seed std of the test return, averaged over the "
            "evaluations after the warm-up (lower = smoother across seeds)."
        ),  # fmt: skip
        Table(smooth_rows, digits=1),
    ]
    if any(r.diverged for r, _ in results):
        blocks.insert(2, Para(DIVERGED_RULE))
    published = _published_rows(by)
    if published:
        blocks += [
            Para(
                "Against a published learning curve at the same number of gradient updates "
                "(Tianshou's MuJoCo benchmark, v3 tasks, 10 seeds; its x axis counts steps "
                "after the random warm-up): ours is the across-seed mean ± std of the test "
                "return at the evaluation where that many updates were done."
            ),  # fmt: skip
            Table([row for row, _ in published]),
        ]
        for row, values in published:
            data[f"{row['method'].lower()}|{row['task']}"]["published"] = values
    ordered = [by[(n, e)] for e in envs for n in names if (n, e) in by]
    for metric, caption in (
        ("return_mean", "Test return (mean ± std over seeds), Figure 2."),
        (
            "reuse_error",
            "Actor-critic reuse error (Sec. 4.3): mean "
            "Q(s, pi(s)) over buffer states - discounted MC test return.",
        ),
    ):
        path = figs / f"{file_slug(sweep)}_{metric}.png"
        plot_curves(ordered, path, metric=metric)
        blocks.append(Figure(path, caption))
    # rliable: each seed's best return over the paper's SAC figure of that task
    norm = {e: PAPER_TABLE2.get(("sac", e), (None,))[0] for e in envs}
    envs_n = [e for e in envs if norm[e] and all((n, e) in by for n in names)]
    aggregates = {}
    if envs_n:
        scores = {
            n.upper(): _stack_runs([by[(n, e)].best() / norm[e] for e in envs_n])
            for n in names
        }  # fmt: skip
        iqm = _rliable_iqm(scores, reps, 0)
        iqm_rows = [{"method": k, "IQM [95% CI]": f"{v[0][0]:.3f} [{v[1][0][0]:.3f}, "
                     f"{v[1][1][0]:.3f}]", "mean [95% CI]": f"{v[0][1]:.3f} [{v[1][0][1]:.3f}, "
                     f"{v[1][1][1]:.3f}]"} for k, v in iqm.items()]  # fmt: skip
        pairs = {}
        for algo in ("sac", "td3"):
            for variant in ("biris", "per"):
                x, y = f"{algo}+{variant}".upper(), algo.upper()
                if x in scores and y in scores:
                    pairs[f"{x} vs {y}"] = (scores[x], scores[y])
        p_rows = []
        for label, p, lo, hi in _rliable_pairs(pairs, reps, 1) if pairs else []:
            p_rows.append({"comparison": label, "P(X > Y) [95% CI]": f"{p:.3f} [{lo:.3f}, "
                                                                      f"{hi:.3f}]"})  # fmt: skip
            aggregates[label] = {"p": p, "ci": [lo, hi]}
        for k, v in iqm.items():
            aggregates[f"IQM {k}"] = {"iqm": float(v[0][0]), "ci": [float(v[1][0][0]),
                                                                    float(v[1][1][0])]}  # fmt: skip
        blocks += [
            Heading("rliable aggregates", 3),
            Para(
                f"Scores: each seed's best test return divided by the paper's SAC figure of "
                f"the task ({', '.join(envs_n)}); stratified-bootstrap 95% CIs ({reps} "
                "resamples). Probability of improvement 0.5 = no difference."
            ),  # fmt: skip
            Table(iqm_rows),
            Table(p_rows) if p_rows else Para("(no X+BIRIS / X pair)"),
        ]
    return blocks, {"table2": data, "aggregates": aggregates}


def _varied_keys(spec: dict) -> list[str]:
    """The parameters an ablation sweep varies: grid keys with more than one value, then
    the keys on which its ``[[variant]]`` blocks differ (a variant without a key has the
    value of ``[fixed]``, or the default); ``["label"]`` if none."""
    grid = [k for k, v in spec.get("grid", {}).items() if len(v) > 1]
    variants, fixed = spec.get("variant", []), spec.get("fixed", {})
    keys = [k for v in variants for k in v if k not in grid]
    differ = [k for k in dict.fromkeys(keys)
              if len({repr(v.get(k, fixed.get(k))) for v in variants}) > 1]  # fmt: skip
    return grid + differ or ["label"]


def _base_index(r, results) -> int | None:
    """Where in ``results`` the run an ablation row with BIRIS on is set against lies:
    BIRIS off, with the same algorithm, replay, task and budget (None where there is none)."""

    def setting(c):
        return c.env, c.algo, c.replay, c.steps

    if r.config.biris_alpha == 0:
        return None
    return next((i for i, (b, _) in enumerate(results)
                 if b.config.biris_alpha == 0 and setting(b.config) == setting(r.config)),
                None)  # fmt: skip


def _ablation_value(config, key: str, label: str):
    """A varied key's value in a row; a BIRIS setting of a run without BIRIS is "n/a"."""
    if key.startswith("biris_") and key != "biris_alpha" and config.biris_alpha == 0:
        return "n/a"
    return getattr(config, key, label)


def _ablation_section(store, sweep, jobs, figs: Path, reps: int, spec: dict):
    from biris.agents.plots import plot_curves

    results = mujoco_results(store, jobs)
    if not results:
        return [Para("No finished jobs yet.")], {}
    varied = _varied_keys(spec)

    def order(x):  # n/a (a run without BIRIS) first, numbers in numeric order, then text
        vals = [_ablation_value(x[0].config, k, x[1]) for k in varied]
        return tuple((-1, 0, "") if v == "n/a" else (0, v, "") if isinstance(v, int | float)
                     else (1, 0, str(v)) for v in vals)  # fmt: skip

    results.sort(key=order)
    # rliable's P(row > the same run with BIRIS off), over each seed's best return
    base = [_base_index(r, results) for r, _ in results]
    best = [r.best()[:, None] for r, _ in results]
    pairs = {i: (best[i], best[b]) for i, b in enumerate(base) if b is not None}
    p_vs_base = {i: (p, lo, hi) for i, p, lo, hi in _rliable_pairs(pairs, reps, 2)
                 } if pairs else {}  # fmt: skip
    rows, labels, data = [], [], {}
    for i, (r, label) in enumerate(results):
        key = {k: _ablation_value(r.config, k, label) for k in varied}
        # the last evaluation, of the seeds that reached it (a diverged one did not)
        final = np.asarray(r.curves["return_mean"])[:, -1]
        ended = ~np.isnan(final)
        final = final[ended]
        rows.append(
            {
                **key,
                "method": r.config.name,
                "env": r.config.env,
                "steps x seeds": f"{r.config.steps} x {len(r.seeds)}" + _diverged_note(r),
                "best return": _pm(r.table2_figure(), len(r.seeds)),
                "best per seed": _pm(r.best_per_seed(), len(r.seeds)),
                "final return": _pm((final.mean(), final.std()), len(final))
                if len(final)
                else "n/a",
                "final reuse error": float(np.asarray(r.curves["reuse_error"])[ended, -1].mean())
                if len(final)
                else "n/a",
            }
        )
        if p_vs_base:
            p, b = p_vs_base.get(i), base[i]
            rows[-1]["P(> BIRIS off) [95% CI] (seeds)"] = (
                f"{p[0]:.2f} [{p[1]:.2f}, {p[2]:.2f}] ({len(r.seeds)} vs "
                f"{len(results[b][0].seeds)})" if p else "")  # fmt: skip
        text = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}"
                         for k, v in key.items())  # fmt: skip
        labels.append(text)
        data[text] = {"key": key, "table2": r.table2_figure(), "best_per_seed": r.best_per_seed(),
                      "smoothness": _smoothness(r),
                      "final": [float(final.mean()), float(final.std())] if len(final)
                               else None,
                      "steps": r.config.steps, "seeds": len(r.seeds),
                      "diverged": _n_diverged(r),
                      "diverged_early": _n_diverged(r, counted=False)}  # fmt: skip
        if i in p_vs_base:
            data[text]["p_vs_biris_off"] = {"p": p_vs_base[i][0], "ci": list(p_vs_base[i][1:])}
    path = figs / f"{file_slug(sweep)}_return_mean.png"
    plot_curves([r for r, _ in results], path, labels=labels)
    blocks = [Para("Best return as in Table 2's sections: the maximum over the evaluations "
                   "after the random warm-up of the across-seed mean test return (best per "
                   "seed: each seed's own maximum); final return: the last evaluation."),
              Table(rows, digits=2), Figure(path, f"Test return (mean ± std over seeds) by "
                                                  f"{', '.join(varied)}.")]  # fmt: skip
    if any(r.diverged for r, _ in results):
        blocks.insert(0, Para(DIVERGED_RULE + " Its final return is of the seeds that ran "
                              "to the end."))  # fmt: skip
    return blocks, {"ablation": data}


def _plain_section(store, sweep, jobs) -> tuple[list[Block], dict]:
    acc: dict[tuple, list[float]] = defaultdict(list)
    for j in jobs:
        if j["status"] != "done":
            continue
        for r in store.metrics(j["job_id"]):
            acc[(j["label"], r["variant"], r["name"])].append(_values(r["value"]))
    rows = [{"job": k[0], "variant": k[1], "metric": k[2], "runs": len(v),
             "mean": float(np.mean(v))} for k, v in sorted(acc.items())]  # fmt: skip
    return [Table(rows)], {}


# ---- the report --------------------------------------------------------------------


def _job_name(j: dict) -> str:
    """A job as the report names it: "sac on HalfCheetah-v5 seeds [3]"."""
    env = f" on {j['params']['env']}" if "env" in j["params"] else ""
    return f"{j['label']}{env} seeds {j['seeds']}"


def build_blocks(store: Store, figs: Path, reps: int = 2000) -> tuple[list[Block], dict]:
    blocks: list[Block] = []
    summary: dict = {}
    sweeps = store.sweeps()
    if not sweeps:
        raise InputError("the store holds no sweep; run `biris sweep FILE --store ...` first")
    for sw in sweeps:
        name, layout = sw["sweep"], sw["layout"]
        jobs = store.jobs(name)
        counts = defaultdict(int)
        for j in jobs:
            counts[j["status"]] += 1
        diverged = [j for j in jobs if j["status"] == "done" and j["info"].get("diverged")]
        n_div = len(diverged)
        revs = sorted({j["git_revision"][:10] for j in jobs if j.get("git_revision")})
        blocks.append(Heading(f"Sweep `{name}` ({layout})"))
        desc = sw["spec"].get("description", "")
        sets = sw["spec"].get("set", [])
        if sets:  # the store holds the file as overridden, which its description may not say
            desc += (" " if desc else "") + "Registered with " + ", ".join(
                f"`--set {s}`" for s in sets) + " over the sweep file."  # fmt: skip
        blocks.append(Para(
            (desc + " " if desc else "")
            + f"{count(len(jobs), 'job')}: {counts['done']} done"
            + (f" ({n_div} diverged)" if n_div else "") + f", {counts['failed']} failed, "
            f"{counts['pending'] + counts['running']} not finished. Code: "
            + (", ".join(f"`{r}`" for r in revs) if revs else "unknown revision") + "."
        ))  # fmt: skip
        if layout == "table1":
            b, data = _table1_section(store, name, jobs, figs, reps)
        elif layout == "grad-steps":
            b, data = _grad_steps_section(store, name, jobs, figs)
        elif layout == "tradeoff":
            b, data = _tradeoff_section(store, name, jobs, figs)
        elif layout == "table2":
            b, data = _table2_section(store, name, jobs, figs, reps)
        elif layout == "ablation":
            b, data = _ablation_section(store, name, jobs, figs, reps, sw["spec"])
        else:
            b, data = _plain_section(store, name, jobs)
        if diverged:
            b.append(Para("Diverged runs (counted with their evaluations before it): " + "; ".join(
                f"{_job_name(j)}: {diverged_text(d)}"
                for j in diverged for d in diverged_records(j["info"], j["seeds"]))))  # fmt: skip
        failed = [j for j in jobs if j["status"] == "failed"]
        if failed:
            b.append(Para("Failed jobs: " + "; ".join(
                f"{_job_name(j)}: {(j['error'] or '').splitlines()[0]}"
                for j in failed)))  # fmt: skip
        blocks += b
        summary[name] = {"layout": layout, "counts": dict(counts), **data}
    from biris.report.claims import claims_table

    rows = claims_table(summary)
    if rows:
        blocks += [
            Heading("The paper's claims (C1-C11)"),
            Para("Each claim judged from the sweeps above, by the rules of "
                 "`biris.report.claims` (stated in each row). MuJoCo claims are judged with "
                 "rliable's probability of improvement and its CI, at the budget given."),
            Table(rows),
        ]  # fmt: skip
        summary["claims"] = rows
    return blocks, summary


def build_report(
    source: str | Path,
    out_dir: str | Path,
    *,
    reps: int = 2000,
    title: str = "biris results report",
) -> list[Path]:
    """Write report.md, report.html, summary.json and figures/*.png into ``out_dir``.

    Everything is built in a temporary folder first, so a failure leaves the previous
    report untouched rather than half replaced, and no folder it made.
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
            blocks, summary = build_blocks(store, tmp / "figures", int(reps))
            head: list[Block] = [
                Heading(title, 1),
                Para(
                    f"Generated by biris {__version__} from `{source}` "
                    f"(`biris report {source} --out {out_dir}`)."
                ),  # fmt: skip
            ]
            blocks = head + blocks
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


def _json(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)
