"""The paper's claims C1-C11, each judged from a report's summary by a stated rule.

Verdicts: "reproduced", "partly reproduced", "not reproduced", or "not testable at this
budget" (with why). MiniGrid claims (C1-C6) count cells of a Table 1 sweep (the one with
the most seeds judges; the others are shown as smaller budgets); MuJoCo
claims (C7-C11) use rliable's probability of improvement P(X > Y) with its 95%
stratified-bootstrap CI: reproduced when the CI lies on the claimed side of 0.5, not
reproduced when it lies on the other side, not testable when it spans 0.5, when every
method scores the same (a saturated task), or with fewer than MIN_SEEDS seeds.
"""

from __future__ import annotations

import math

from biris._format import count, format_mean_std
from biris.published import PAPER_TABLE2_TASKS

FULL_STEPS = 1_000_000
MIN_SEEDS = 5
"""Fewer seeds per method than this give no usable bootstrap CI: such claims are reported
with the direction the data points but judged not testable."""
SIZE_ORDER = (("5x5", "6x6", "8x8", "16x16"), ("5x5-random", "6x6-random"))


def _row(
    claim: str, evidence: str, budget: str, verdict: str, sweep: str | None = None, size: tuple = ()
) -> dict:
    """A claim judged on one budget; ``sweep`` and ``size`` (see ``budget_size``) say which
    budget, so that ``claims_table`` can pick the largest (they are not shown)."""
    return {
        "claim": claim,
        "evidence": evidence,
        "budget": budget,
        "verdict": verdict,
        "_sweep": sweep,
        "_size": size,
    }


def budget_size(data: dict) -> tuple[int, int, int]:
    """How large a MuJoCo sweep's budget is, for ordering: (most steps of a run, fewest
    seeds of a method, tasks), from its ``table2`` or ``ablation`` summary cells."""
    cells = list(data.values())
    if not cells:
        return (0, 0, 0)
    tasks = {k.split("|")[1] for k in data if "|" in k}
    return (max(c["steps"] for c in cells), min(c["seeds"] for c in cells), len(tasks))


def _count_verdict(n: int, total: int, partly_at: float = 0.75) -> str:
    if total == 0:
        return "not testable at this budget (no cells)"
    if n == total:
        return "reproduced"
    return "partly reproduced" if n >= partly_at * total else "not reproduced"


def _table1_claims(t1: dict, tradeoff: dict | None = None, name: str | None = None) -> list[dict]:
    rows = t1.get("table1_rows", [])
    if not rows:
        return []
    by = {(r["task"], r["m"], r["method"]): r for r in rows}
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    sizes = sorted({r["m"] for r in rows})
    seeds = sorted({r["seeds"] for r in rows})
    budget = f"{len(tasks)} tasks x m in {sizes}, {count(seeds, 'seed')} per cell, 20 Adam steps"
    out = []

    def rel(t, m, me):
        r = by.get((t, m, me))
        return None if r is None else r["rel_bias"]

    cells = [(t, m) for t in tasks for m in sizes if (t, m, "PG+IS") in by]
    n = sum(by[(t, m, "PG+IS")]["mean_j_hat"] > by[(t, m, "PG+IS")]["mean_j"] for t, m in cells)
    out.append(
        _row(
            "C1 PG+IS overestimates (mean J_hat > mean J) in every cell",
            f"{n}/{len(cells)} cells",
            budget,
            _count_verdict(n, len(cells)),
        )
    )

    seqs = ok = 0
    for me in ("PG+IS", "PG+WIS"):
        for m in sizes:
            for order in SIZE_ORDER:
                vals = [rel(t, m, me) for t in order if rel(t, m, me) is not None]
                if len(vals) >= 2:
                    seqs += 1
                    ok += all(a < b for a, b in zip(vals, vals[1:]))
    out.append(
        _row(
            "C2 the relative reuse bias grows with grid size",
            f"increasing along 5x5 < 6x6 < 8x8 < 16x16 (and 5x5-random < 6x6-random) "
            f"in {ok}/{seqs} (estimator, m) sequences",
            budget,
            _count_verdict(ok, seqs),
        )
    )

    if len(sizes) >= 2:
        lo, hi = sizes[0], sizes[-1]
        pairs = [
            (t, me)
            for t in tasks
            for me in ("PG+IS", "PG+WIS")
            if rel(t, lo, me) is not None and rel(t, hi, me) is not None
        ]
        n = sum(rel(t, hi, me) < rel(t, lo, me) for t, me in pairs)
        out.append(
            _row(
                f"C3 it shrinks as the buffer grows from {lo} to {hi}",
                f"smaller at m={hi} in {n}/{len(pairs)} (task, estimator) pairs",
                budget,
                _count_verdict(n, len(pairs)),
            )
        )

    pairs = [(t, m) for t, m in cells if (t, m, "PG+WIS") in by]
    n = sum(abs(rel(t, m, "PG+WIS")) < abs(rel(t, m, "PG+IS")) for t, m in pairs)
    out.append(
        _row(
            "C4 WIS has a smaller reuse bias than IS",
            f"{n}/{len(pairs)} cells",
            budget,
            _count_verdict(n, len(pairs)),
        )
    )

    pairs = [
        (t, m, me) for t, m in cells for me in ("PG+IS", "PG+WIS") if (t, m, me + "+BIRIS") in by
    ]
    n = sum(abs(rel(t, m, me + "+BIRIS")) < abs(rel(t, m, me)) for t, m, me in pairs)
    inside = sum(
        by[(t, m, me + "+BIRIS")]["rel_bias_lo"]
        <= by[(t, m, me + "+BIRIS")]["paper_rel_bias"]
        <= by[(t, m, me + "+BIRIS")]["rel_bias_hi"]
        for t, m, me in pairs
    )
    imp = {
        me: [by[(t, m, me)]["improvement"] for t, m in cells if (t, m, me) in by]
        for me in ("PG+IS", "PG+WIS", "PG+IS+BIRIS", "PG+WIS+BIRIS")
    }
    mean = {k: (sum(v) / len(v) if v else math.nan) for k, v in imp.items()}
    agg = t1.get("aggregates", {})
    p_text = "; ".join(
        f"{k}: P(smaller |error|) {v['p_smaller_error']:.2f} "
        f"[{v['p_smaller_error_ci'][0]:.2f}, {v['p_smaller_error_ci'][1]:.2f}], "
        f"P(larger improvement) {v['p_larger_improvement']:.2f} "
        f"[{v['p_larger_improvement_ci'][0]:.2f}, {v['p_larger_improvement_ci'][1]:.2f}]"
        for k, v in agg.items()
    )
    if pairs and n >= 0.9 * len(pairs):
        verdict = (
            "reproduced"
            if inside >= len(pairs) / 2
            else (
                "partly reproduced: the direction, not the size (the paper's BIRIS figure lies "
                "inside our CI in few cells)"
            )
        )
    else:
        verdict = _count_verdict(n, len(pairs))
    out.append(
        _row(
            "C5 BIRIS reduces the reuse bias of IS and WIS in almost every cell; its cost",
            f"|bias| lower in {n}/{len(pairs)} (cell, estimator) pairs; the paper's BIRIS figure "
            f"inside our 95% CI in {inside}/{len(pairs)}; mean true improvement PG+IS "
            f"{mean['PG+IS']:.4f} -> +BIRIS {mean['PG+IS+BIRIS']:.4f}, PG+WIS {mean['PG+WIS']:.4f} "
            f"-> +BIRIS {mean['PG+WIS+BIRIS']:.4f}; {p_text}. "
            + (
                "Against fewer or smaller steps at equal true improvement (paired bootstrap, "
                f"95%), of {tradeoff['comparable']} points: BIRIS lower in {tradeoff['wins']}, the "
                f"remedies lower in {tradeoff['losses']}, no clear difference in "
                f"{tradeoff['unclear']}"
                if tradeoff
                else "No tradeoff sweep in the store (fewer or smaller steps)"
            ),
            budget,
            verdict,
        )
    )

    delta = max(r["delta"] for r in rows)
    cov = min(r["bound_coverage"] for r in rows)
    out.append(
        _row(
            f"C6 Theorem 4's bound holds with frequency >= 1 - delta ({1 - delta:g})",
            f"lowest coverage over {len(rows)} (cell, method) pairs: {cov:.3f}",
            budget,
            "reproduced" if cov >= 1 - delta else "not reproduced",
        )
    )
    size = (min(seeds), len(tasks), len(sizes))  # more seeds judge first
    for r in out:
        r["_sweep"], r["_size"] = name, size
    return out


def _p_verdict(
    p: dict | None, claimed_side: str, saturated: bool, seeds: int = MIN_SEEDS, tied: bool = False
) -> str:
    """``saturated``: every method of the sweep reaches the same score; ``tied``: the two
    of the pair score the same in every seed of every task."""
    if saturated:
        return "not testable at this budget: every method reaches the same score (saturated)"
    if tied:
        return "not testable at this budget: both score the same in every seed (saturated)"
    if p is None:  # the pair ran, but rliable had no scores: a task without the paper's figure
        return (
            "not testable at this budget: no CI (rliable scores need every variant of the "
            "sweep on a task of Table 2)"
        )
    lo, hi = p["ci"]
    if seeds < MIN_SEEDS:
        way = (
            "neither way"
            if p["p"] == 0.5
            else "the claimed way"
            if (p["p"] > 0.5) == (claimed_side == ">")
            else "against it"
        )
        return (
            f"not testable at this budget: too few seeds for a CI ({seeds}, at least "
            f"{MIN_SEEDS}; P = {p['p']:.2f} points {way})"
        )
    above, below = lo > 0.5, hi < 0.5
    if claimed_side == ">":  # the claim: X better than Y
        if above:
            return "reproduced"
        if below:
            return "not reproduced"
    else:  # the claim: X not better than Y
        if above:
            return "not reproduced"
        if below:
            return "reproduced"
    return f"not testable at this budget: the CI [{lo:.2f}, {hi:.2f}] spans 0.5"


def _mujoco_claims(summary: dict) -> list[dict]:
    out, c11 = [], []
    # the claims are the paper's: judged on its tasks only (a sweep on a task of one's own
    # has its own section, and no verdict here)
    t2s = [
        (k, v, paper)
        for k, v in summary.items()
        if v.get("layout") == "table2"
        and (
            paper := {
                c: x
                for c, x in (v.get("table2") or {}).items()
                if c.split("|")[1] in PAPER_TABLE2_TASKS
            }
        )
    ]
    for name, t2, data in t2s:
        agg = t2.get("aggregates", {})
        envs = sorted({k.split("|")[1] for k in data})
        steps = sorted({v["steps"] for v in data.values()})
        seeds = sorted({v["seeds"] for v in data.values()})
        budget = (
            f"sweep {name}: {', '.join(envs)}; {'/'.join(map(str, steps))} steps, "
            f"{count(seeds, 'seed')} (the paper: 1M, 10)"
        )
        n_failed = t2.get("counts", {}).get("failed", 0)
        verb = "is" if n_failed == 1 else "are"
        failed = (
            f"; {count(n_failed, 'job')} of the sweep failed and {verb} not counted "
            "(the sweep's section gives the error)"
            if n_failed
            else ""
        )
        n_div = sum(v.get("diverged", 0) for v in data.values())
        if n_div:
            failed += (
                f"; {count(n_div, 'run')} diverged (a NaN loss) and "
                f"{'counts' if n_div == 1 else 'count'} with the evaluations before "
                "it"
            )
        n_early = sum(v.get("diverged_early", 0) for v in data.values())
        if n_early:
            its, verb = ("its", "is") if n_early == 1 else ("their", "are")
            failed += (
                f"; {count(n_early, 'run')} diverged before {its} first evaluation "
                f"and {verb} not counted"
            )
        figs = [v["table2"] for v in data.values()]
        saturated = (
            len(figs) >= 2
            and len({round(f[0], 6) for f in figs}) == 1
            and all(f[1] == 0 for f in figs)
        )

        def fig(n, e, data=data):
            v = data.get(f"{n}|{e}")
            return None if v is None else v["table2"][0]

        for claim, pairs, side in (
            (
                "C7 SAC+BIRIS >= SAC and TD3+BIRIS >= TD3 in best return",
                (("SAC+BIRIS", "SAC"), ("TD3+BIRIS", "TD3")),
                ">",
            ),
            (
                "C8 PER does not beat uniform replay",
                (("SAC+PER", "SAC"), ("TD3+PER", "TD3")),
                "not >",
            ),
        ):
            parts, verdicts = [], []
            for x, y in pairs:
                cells = [
                    data[f"{n}|{e}"]
                    for n in (x.lower(), y.lower())
                    for e in envs
                    if f"{n}|{e}" in data
                ]
                best = [
                    (
                        data[f"{x.lower()}|{e}"]["best_per_seed"],
                        data[f"{y.lower()}|{e}"]["best_per_seed"],
                    )
                    for e in envs
                    if f"{x.lower()}|{e}" in data and f"{y.lower()}|{e}" in data
                ]
                if not best:
                    continue  # the pair is not in this sweep
                pair_seeds = min(c["seeds"] for c in cells)
                tied = all(bx[0] == by[0] and bx[1] == by[1] == 0 for bx, by in best)
                p = agg.get(f"{x} vs {y}")
                per_env = ", ".join(
                    f"{e} {fig(x.lower(), e):.1f} vs {fig(y.lower(), e):.1f}"
                    for e in envs
                    if fig(x.lower(), e) is not None and fig(y.lower(), e) is not None
                )
                ptxt = (
                    ""
                    if p is None
                    else f"; P({x} > {y}) {p['p']:.2f} [{p['ci'][0]:.2f}, {p['ci'][1]:.2f}]"
                )
                parts.append(f"{x} vs {y}: {per_env}{ptxt}")
                v = _p_verdict(p, side, saturated, pair_seeds, tied)
                if v in ("reproduced", "not reproduced") and max(steps) < FULL_STEPS:
                    v += f" at this budget ({count(pair_seeds, 'seed')})"  # not the 1M claim
                verdicts.append(f"{x}: {v}")
            if parts:
                out.append(
                    _row(
                        claim,
                        "; ".join(parts) + failed,
                        budget,
                        "; ".join(verdicts),
                        name,
                        budget_size(data) + (len(parts),),
                    )
                )
        parts, n, total, pair_seeds, low = [], 0, 0, [], 0
        for algo in ("sac", "td3"):
            for e in envs:
                a, b = data.get(f"{algo}+biris|{e}"), data.get(f"{algo}|{e}")
                if a and b:
                    total += 1
                    pair_seeds.append(min(a["seeds"], b["seeds"]))
                    n += a["smoothness"] < b["smoothness"]
                    # a curve that stays low spreads less: say where smoother is also worse
                    low += a["smoothness"] < b["smoothness"] and a["table2"][0] < b["table2"][0]
                    parts.append(
                        f"{algo.upper()} {e}: {a['smoothness']:.1f} vs {b['smoothness']:.1f}"
                    )
        # the spread of the whole curve, not its best point: measurable on a saturated task
        if not total:
            continue
        verdict = _count_verdict(n, total, 1.0)
        if min(pair_seeds) < MIN_SEEDS:
            verdict = (
                f"not testable at this budget: too few seeds to measure a spread "
                f"({min(pair_seeds)}, at least {MIN_SEEDS}; lower in {n}/{total} "
                "pairs)"
            )
        elif max(steps) < FULL_STEPS:
            verdict += f" at this budget ({n}/{total} pairs, {count(min(pair_seeds), 'seed')})"
        if low:
            verdict += (
                f"; in {low} of the {n} lower-spread pairs the +BIRIS best return is "
                "lower too (a curve that stays low spreads less)"
            )
        c11.append(
            _row(
                "C11 BIRIS curves are smoother (lower std across seeds)",
                "mean across-seed std over the curve, +BIRIS vs base: " + "; ".join(parts),
                budget,
                verdict,
                name,
                budget_size(data) + (total,),
            )
        )
    if not t2s:
        out += [
            _row(c, "no Table 2 sweep in the store", "-", "not testable: not run")
            for c in (
                "C7 SAC+BIRIS >= SAC and TD3+BIRIS >= TD3 in best return",
                "C8 PER does not beat uniform replay",
            )
        ]
        c11 = [
            _row(
                "C11 BIRIS curves are smoother (lower std across seeds)",
                "no Table 2 sweep in the store",
                "-",
                "not testable: not run",
            )
        ]
    return out + _ablation_claims(summary) + c11


def _ablation_claims(summary: dict) -> list[dict]:
    size = budget_size  # the largest budget judges: most steps, then most seeds
    found = {"biris_beta": None, "biris_alpha": None}
    for name, v in summary.items():
        # the paper's ablations only: on its tasks (every row's env one of Table 2's)
        if (
            v.get("layout") == "ablation"
            and v.get("ablation")
            and all(
                r.get("env", PAPER_TABLE2_TASKS[0]) in PAPER_TABLE2_TASKS
                for r in v["ablation"].values()
            )
        ):
            keys = next(iter(v["ablation"].values()))["key"]
            for k in found:
                if set(keys) == {k} and (
                    found[k] is None or size(v["ablation"]) > size(found[k][1])
                ):
                    found[k] = (name, v["ablation"])
    out = []
    for key, claim in (
        ("biris_beta", "C9 beta in {-0.5, -1, -2} alike, beta = -10 collapses (SAC, Ant)"),
        ("biris_alpha", "C10 alpha in {0.01, 0.05, 0.1} performs alike (TD3, HalfCheetah)"),
    ):
        if found[key] is None:
            out.append(
                _row(claim, "no such ablation sweep in the store", "-", "not testable: not run")
            )
            continue
        name, data = found[key]
        vals = {v["key"][key]: v for v in data.values()}
        steps = sorted({v["steps"] for v in data.values()})
        seeds = sorted({v["seeds"] for v in data.values()})
        budget = f"sweep {name}: {'/'.join(map(str, steps))} steps, {count(seeds, 'seed')}"
        ev = ", ".join(
            f"{key} {k:g}: {format_mean_std(v['table2'], v['seeds'])}"
            for k, v in sorted(vals.items())
        )
        alike = [v for k, v in vals.items() if key == "biris_alpha" or k > -5]
        spread = max(v["table2"][0] for v in alike) - min(v["table2"][0] for v in alike)
        noise = max(v["table2"][1] for v in alike)
        ok = spread <= 2 * noise if noise > 0 else spread == 0
        verdict = "alike" if ok else "not alike"
        if key == "biris_beta":
            low = [v for k, v in vals.items() if k <= -5]
            if low:
                collapse = low[0]["table2"][0] < 0.5 * min(v["table2"][0] for v in alike)
                verdict += f"; beta = -10 {'collapses' if collapse else 'does not collapse'}"
                ok = ok and collapse
        if min(seeds) < 2:
            verdict = (
                f"not testable at this budget ({verdict} by the rule, but one seed gives "
                "no spread to judge 'alike' against)"
            )
        elif min(seeds) < MIN_SEEDS:
            verdict = (
                f"not testable at this budget ({verdict} at {max(steps)} steps, but "
                f"{min(seeds)} seeds, at least {MIN_SEEDS})"
            )
        elif max(steps) < FULL_STEPS:  # as C7's: a verdict of its budget, not the 1M claim
            verdict = (
                f"reproduced at this budget ({count(min(seeds), 'seed')})"
                if ok
                else f"not reproduced at this budget ({verdict}, {count(min(seeds), 'seed')})"
            )
        else:
            verdict = "reproduced" if ok else f"not reproduced ({verdict})"
        out.append(
            _row(
                claim,
                ev + f"; spread {spread:.1f} against a largest std of {noise:.1f}",
                budget,
                verdict,
                name,
                size(data),
            )
        )
    return out


def _judged(summary: dict) -> list[dict]:
    """Every claim at every budget judged, in the order C1 ... C11."""
    t1 = [(k, v) for k, v in summary.items() if v.get("layout") == "table1"]
    has_mujoco = any(v.get("layout") in ("table2", "ablation") for v in summary.values())
    if not t1 and not has_mujoco:
        return []
    tr = next(
        (
            v["tradeoff"]
            for v in summary.values()
            if v.get("layout") == "tradeoff" and v.get("tradeoff")
        ),
        None,
    )
    rows = [r for name, data in t1 for r in _table1_claims(data, tr, name)]
    rows += _mujoco_claims(summary)
    order = {}  # C1 ... C11 as first met; a claim's budgets largest first (a stable sort)
    for r in rows:
        order.setdefault(r["claim"].split()[0], len(order))
    return sorted(rows, key=lambda r: (order[r["claim"].split()[0]], tuple(-x for x in r["_size"])))


def claims_table(summary: dict) -> list[dict]:
    """One row per claim for a report's summary (empty if it holds no paper experiment):
    its verdict at the largest budget judged (most steps, then most seeds, then most
    tasks), that budget and its evidence, and the sweeps of the smaller budgets judged
    too (``claims_by_budget``). Each row also names, as ``sweep``, the sweep it comes
    from (None where there is none)."""
    out, seen = [], set()
    for r in _judged(summary):
        key = r["claim"].split()[0]
        if key in seen:
            out[-1]["smaller budgets"].append(r["_sweep"])
            continue
        seen.add(key)
        out.append(
            {
                "claim": r["claim"],
                "verdict": r["verdict"],
                "budget": r["budget"],
                "evidence": r["evidence"],
                "smaller budgets": [],
                "sweep": r["_sweep"],
            }
        )
    for r in out:
        r["smaller budgets"] = ", ".join(r["smaller budgets"]) or "-"
    return out


def claims_by_budget(summary: dict) -> list[dict]:
    """The claims judged at a smaller budget than ``claims_table``'s, one row per (claim,
    sweep), largest budget first: what each smaller budget gave, by the same rules."""
    out, seen = [], set()
    for r in _judged(summary):
        key = r["claim"].split()[0]
        if key in seen:
            out.append({k: r[k] for k in ("claim", "budget", "verdict", "evidence")})
        seen.add(key)
    return out
