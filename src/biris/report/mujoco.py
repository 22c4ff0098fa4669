"""The MuJoCo sections of a report: Table 2 (``table2``) and the ablations
(``ablation``), read from the stored curves as ``RunResult`` (plain data, no JAX)."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from biris._format import count
from biris._format import format_mean_std as _pm
from biris.agents.plots import plot_curves
from biris.agents.result import EVAL_FIELDS, RunResult, diverged_records
from biris.experiments.kinds import MujocoKind
from biris.experiments.store import Store
from biris.experiments.sweep import file_slug
from biris.published import PAPER_TABLE2, TIANSHOU_CURVES
from biris.report.aggregates import rliable_iqm, rliable_pairs, stack_runs
from biris.report.common import group_jobs, value_of
from biris.report.document import Block, Figure, Heading, Para, Table


def mujoco_results(store: Store, jobs: list[dict]):
    """(RunResult, label) per parameter group, seeds of its jobs merged. A seed that
    diverged (a NaN loss) has no evaluations after it: NaN there, and its entry of the
    job's ``info`` in the result's ``diverged``; one that diverged before its first
    evaluation is not among the result's seeds (``counted`` False in its entry), and a
    group of only such seeds has no result."""
    kind = MujocoKind()
    out = []
    for group in group_jobs(jobs).values():
        params = group[0]["params"]
        per_seed: dict[int, dict[str, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
        wall, diverged = 0.0, []
        for j in group:
            wall += j["wall_s"] or 0.0
            rows = store.curves(j["job_id"])
            reached = {r["seed"] for r in rows}
            diverged += [
                d | {"counted": bool(reached & set(d["seeds"]))}
                for d in diverged_records(j["info"], j["seeds"])
            ]
            for r in rows:
                per_seed[r["seed"]][r["name"]][r["step"]] = value_of(r["value"])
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
        rows.append(
            (
                {
                    "method": name.upper(),
                    "task": env,
                    "updates": u,
                    "steps (ours)": u + warmup,
                    "ours": _pm(ours, len(r.seeds)),
                    "Tianshou": _pm(theirs),
                    "ours / Tianshou": f"{ours[0] / theirs[0]:.2f}" if theirs[0] > 0 else "",
                },
                {"updates": u, "ours": ours, "tianshou": theirs},
            )
        )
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
        parts.append(
            f"{m} more diverged before {'its' if m == 1 else 'their'} first evaluation, not counted"
        )
    return f" ({'; '.join(parts)})" if parts else ""


def table2_section(store, sweep, jobs, figs: Path, reps: int) -> tuple[list[Block], dict]:
    results = mujoco_results(store, jobs)
    if not results:
        return [Para("No finished jobs yet.")], {}
    order = ["sac", "sac+per", "sac+biris", "td3", "td3+per", "td3+biris"]
    names = sorted(
        {r.config.name for r, _ in results}, key=lambda n: (order.index(n) if n in order else 99, n)
    )
    envs = list(
        dict.fromkeys(r.config.env for r, _ in sorted(results, key=lambda x: x[0].config.env))
    )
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
            data[f"{n}|{e}"] = {
                "table2": fig,
                "best_per_seed": r.best_per_seed(),
                "smoothness": smooth,
                "steps": r.config.steps,
                "seeds": len(r.seeds),
                "paper": paper,
                "diverged": _n_diverged(r),
                "diverged_early": _n_diverged(r, counted=False),
            }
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
        ),
        Table(table, bold),
        Para("Alternative figure: mean ± std over seeds of each seed's best evaluation."),
        Table(best_rows),
        Para(
            "Curve spread (C11): across-seed std of the test return, averaged over the "
            "evaluations after the warm-up (lower = smoother across seeds)."
        ),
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
            ),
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
            n.upper(): stack_runs([by[(n, e)].best() / norm[e] for e in envs_n]) for n in names
        }
        iqm = rliable_iqm(scores, reps, 0)
        iqm_rows = [
            {
                "method": k,
                "IQM [95% CI]": f"{v[0][0]:.3f} [{v[1][0][0]:.3f}, {v[1][1][0]:.3f}]",
                "mean [95% CI]": f"{v[0][1]:.3f} [{v[1][0][1]:.3f}, {v[1][1][1]:.3f}]",
            }
            for k, v in iqm.items()
        ]
        pairs = {}
        for algo in ("sac", "td3"):
            for variant in ("biris", "per"):
                x, y = f"{algo}+{variant}".upper(), algo.upper()
                if x in scores and y in scores:
                    pairs[f"{x} vs {y}"] = (scores[x], scores[y])
        p_rows = []
        for label, p, lo, hi in rliable_pairs(pairs, reps, 1) if pairs else []:
            p_rows.append(
                {"comparison": label, "P(X > Y) [95% CI]": f"{p:.3f} [{lo:.3f}, {hi:.3f}]"}
            )
            aggregates[label] = {"p": p, "ci": [lo, hi]}
        for k, v in iqm.items():
            aggregates[f"IQM {k}"] = {
                "iqm": float(v[0][0]),
                "ci": [float(v[1][0][0]), float(v[1][1][0])],
            }
        blocks += [
            Heading("rliable aggregates", 3),
            Para(
                f"Scores: each seed's best test return divided by the paper's SAC figure of "
                f"the task ({', '.join(envs_n)}); stratified-bootstrap 95% CIs ({reps} "
                "resamples). Probability of improvement 0.5 = no difference."
            ),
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
    differ = [
        k for k in dict.fromkeys(keys) if len({repr(v.get(k, fixed.get(k))) for v in variants}) > 1
    ]
    return grid + differ or ["label"]


def _base_index(r, results) -> int | None:
    """Where in ``results`` the run an ablation row with BIRIS on is set against lies:
    BIRIS off, with the same algorithm, replay, task and budget (None where there is none)."""

    def setting(c):
        return c.env, c.algo, c.replay, c.steps

    if r.config.biris_alpha == 0:
        return None
    return next(
        (
            i
            for i, (b, _) in enumerate(results)
            if b.config.biris_alpha == 0 and setting(b.config) == setting(r.config)
        ),
        None,
    )


def _ablation_value(config, key: str, label: str):
    """A varied key's value in a row; a BIRIS setting of a run without BIRIS is "n/a"."""
    if key.startswith("biris_") and key != "biris_alpha" and config.biris_alpha == 0:
        return "n/a"
    return getattr(config, key, label)


def ablation_section(store, sweep, jobs, figs: Path, reps: int, spec: dict):
    results = mujoco_results(store, jobs)
    if not results:
        return [Para("No finished jobs yet.")], {}
    varied = _varied_keys(spec)

    def order(x):  # n/a (a run without BIRIS) first, numbers in numeric order, then text
        vals = [_ablation_value(x[0].config, k, x[1]) for k in varied]
        return tuple(
            (-1, 0, "")
            if v == "n/a"
            else (0, v, "")
            if isinstance(v, int | float)
            else (1, 0, str(v))
            for v in vals
        )

    results.sort(key=order)
    # rliable's P(row > the same run with BIRIS off), over each seed's best return
    base = [_base_index(r, results) for r, _ in results]
    best = [r.best()[:, None] for r, _ in results]
    pairs = {i: (best[i], best[b]) for i, b in enumerate(base) if b is not None}
    p_vs_base = {i: (p, lo, hi) for i, p, lo, hi in rliable_pairs(pairs, reps, 2)} if pairs else {}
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
                f"{len(results[b][0].seeds)})"
                if p
                else ""
            )
        text = ", ".join(
            f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in key.items()
        )
        labels.append(text)
        data[text] = {
            "key": key,
            "table2": r.table2_figure(),
            "best_per_seed": r.best_per_seed(),
            "smoothness": _smoothness(r),
            "final": [float(final.mean()), float(final.std())] if len(final) else None,
            "steps": r.config.steps,
            "seeds": len(r.seeds),
            "env": r.config.env,
            "diverged": _n_diverged(r),
            "diverged_early": _n_diverged(r, counted=False),
        }
        if i in p_vs_base:
            data[text]["p_vs_biris_off"] = {"p": p_vs_base[i][0], "ci": list(p_vs_base[i][1:])}
    path = figs / f"{file_slug(sweep)}_return_mean.png"
    plot_curves([r for r, _ in results], path, labels=labels)
    blocks = [
        Para(
            "Best return as in Table 2's sections: the maximum over the evaluations "
            "after the random warm-up of the across-seed mean test return (best per "
            "seed: each seed's own maximum); final return: the last evaluation."
        ),
        Table(rows, digits=2),
        Figure(path, f"Test return (mean ± std over seeds) by {', '.join(varied)}."),
    ]
    if any(r.diverged for r, _ in results):
        blocks.insert(
            0, Para(DIVERGED_RULE + " Its final return is of the seeds that ran to the end.")
        )
    return blocks, {"ablation": data}


def _mean_ci(x: np.ndarray) -> str:
    """Mean of ``x`` with its 95% percentile-bootstrap CI (the mean alone for one value)."""
    from biris.ope.reuse import bootstrap_ci

    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    if len(x) < 2:
        return f"{x.mean():.1f}" if len(x) else "n/a"
    lo, hi = bootstrap_ci(lambda a, axis=-1: np.mean(a, axis=axis), x)
    return f"{x.mean():.1f} [{lo:.1f}, {hi:.1f}]"


def curves_section(store, sweep, jobs, figs: Path, reps: int) -> tuple[list[Block], dict]:
    """Any task's training runs (a user's own sweep, ``biris train --store``): return and
    reuse-error curves with std bands, best return with a CI, and rliable's probability
    that one variant beats another on the same task."""
    results = mujoco_results(store, jobs)
    if not results:
        return [Para("No finished jobs yet.")], {}
    results.sort(key=lambda x: (x[0].config.env, x[1]))
    rows, data = [], {}
    for r, label in results:
        key = f"{label}|{r.config.env}"
        final = np.asarray(r.curves["return_mean"])[:, -1]
        ended = ~np.isnan(final)
        rows.append(
            {
                "variant": label,
                "env": r.config.env,
                "steps x seeds": f"{r.config.steps} x {len(r.seeds)}" + _diverged_note(r),
                "best return": _pm(r.table2_figure(), len(r.seeds)),
                "best per seed [95% CI]": _mean_ci(r.best()),
                "final return": _pm((final[ended].mean(), final[ended].std()), int(ended.sum()))
                if ended.any()
                else "n/a",
                "final reuse error": float(np.asarray(r.curves["reuse_error"])[ended, -1].mean())
                if ended.any()
                else "n/a",
            }
        )
        data[key] = {
            "table2": r.table2_figure(),
            "best_per_seed": r.best_per_seed(),
            "seeds": len(r.seeds),
            "steps": r.config.steps,
            "diverged": _n_diverged(r),
        }
    pairs = {}
    for i, (x, lx) in enumerate(results):
        for y, ly in results[i + 1 :]:
            if x.config.env == y.config.env:
                pairs[f"{lx} vs {ly} ({x.config.env})"] = (x.best()[:, None], y.best()[:, None])
    blocks: list[Block] = [
        Para(
            "Best return: the maximum over the evaluations after the random warm-up of "
            "the across-seed mean test return (std at that evaluation); best per seed: the "
            "mean of each seed's best, with a 95% bootstrap CI over seeds."
        ),
        Table(rows, digits=2),
    ]
    if any(r.diverged for r, _ in results):
        blocks.insert(0, Para(DIVERGED_RULE))
    if pairs:
        p_rows = []
        for label, p, lo, hi in rliable_pairs(pairs, reps, 3):
            p_rows.append(
                {"comparison": label, "P(X > Y) [95% CI]": f"{p:.3f} [{lo:.3f}, {hi:.3f}]"}
            )
            data[f"P {label}"] = {"p": p, "ci": [lo, hi]}
        blocks += [
            Heading("rliable aggregates", 3),
            Para(
                "Probability of improvement (Agarwal et al. 2021) of each variant over "
                "another on the same task, over each seed's best return; stratified-"
                f"bootstrap 95% CIs ({reps} resamples). 0.5 = no difference."
            ),
            Table(p_rows),
        ]
    labels = [f"{label}" for _, label in results]
    for metric, caption in (
        ("return_mean", "Test return (mean ± std over seeds)."),
        (
            "reuse_error",
            "Actor-critic reuse error (Sec. 4.3): mean Q(s, "
            "pi(s)) over buffer states - discounted MC test return.",
        ),
    ):
        path = figs / f"{file_slug(sweep)}_{metric}.png"
        plot_curves([r for r, _ in results], path, metric=metric, labels=labels)
        blocks.append(Figure(path, caption))
    return blocks, {"curves": data}
