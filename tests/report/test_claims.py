"""The claim rules of biris.report.claims on hand-made section data."""

from biris.report.aggregates import Improvement
from biris.report.claim import claims_by_budget, claims_table, judge_claims
from biris.report.claims.mujoco import p_verdict
from biris.report.layout import SweepInfo
from biris.report.layouts.ablation import AblationData, AblationRow
from biris.report.layouts.table1 import MethodCell, Table1Data
from biris.report.layouts.table2 import Table2Cell, Table2Data


def sweep(name, failed=0):
    return SweepInfo(name, {}, {"done": 1, "failed": failed}, 10)


def t1_row(task, m, method, rel, j_hat=2.0, j=1.0, lo=None, hi=None, paper=0.5, cov=1.0):
    return MethodCell(
        task=task,
        m=m,
        method=method,
        seeds=50,
        rel_bias=rel,
        rel_bias_lo=rel - 0.1 if lo is None else lo,
        rel_bias_hi=rel + 0.1 if hi is None else hi,
        paper_rel_bias=paper,
        mean_j=j,
        mean_j_hat=j_hat,
        improvement=0.01,
        bound_coverage=cov,
        delta=0.05,
    )


def table1(rows, name="t"):
    return Table1Data(sweep(name), results=tuple(rows))


def table(*sections):
    return claims_table(judge_claims(sections))


def verdicts(*sections):
    return {r["claim"].split()[0]: r["verdict"] for r in table(*sections)}


def test_table1_rules():
    rows = []
    for m, scale in ((30, 2.0), (50, 1.0)):
        for k, task in enumerate(("5x5", "6x6", "8x8", "16x16")):
            base = scale * (k + 1)
            rows += [
                t1_row(task, m, "PG+IS", base),
                t1_row(task, m, "PG+WIS", base / 2),
                t1_row(task, m, "PG+IS+BIRIS", base / 4, paper=base / 4),
                t1_row(task, m, "PG+WIS+BIRIS", base / 8, paper=base / 8),
            ]
    v = verdicts(table1(rows))
    assert v["C1"] == v["C2"] == v["C3"] == v["C4"] == v["C5"] == v["C6"] == "reproduced"
    assert v["C7"] == "not testable: not run" and v["C9"] == "not testable: not run"
    # one cell where IS underestimates, and coverage below 1 - delta
    rows[0] = t1_row("5x5", 30, "PG+IS", 2.0, j_hat=0.5, cov=0.9)
    v = verdicts(table1(rows))
    assert v["C1"] == "partly reproduced" and v["C6"] == "not reproduced"
    # BIRIS lowers the bias but the paper's figure lies outside our CIs: the direction only
    rows = [r._replace(paper_rel_bias=99.0) for r in rows]
    assert verdicts(table1(rows))["C5"].startswith("partly reproduced")


def p(low, high, value=0.75):
    return Improvement("X vs Y", value, low, high)


def test_probability_verdicts():
    assert p_verdict(p(0.6, 0.9), ">", False) == "reproduced"
    assert p_verdict(p(0.1, 0.4), ">", False) == "not reproduced"
    assert "spans 0.5" in p_verdict(p(0.3, 0.8), ">", False)
    assert p_verdict(p(0.1, 0.4), "not >", False) == "reproduced"
    assert p_verdict(p(0.6, 0.9), "not >", False) == "not reproduced"
    assert "saturated" in p_verdict(p(0.6, 0.9), ">", True)
    assert "saturated" in p_verdict(p(0.5, 0.5, 0.5), ">", False, tied=True)
    # a zero-width CI at 0.5 is not a tie by itself: it can be one task lost and another
    # won in every resample
    assert "saturated" not in p_verdict(p(0.5, 0.5, 0.5), ">", False)
    assert "P = 0.50 points neither way" in p_verdict(p(0.5, 0.5, 0.5), ">", False, seeds=1)


def mujoco(
    figs, steps=20_000, agg=None, seeds=5, env="Walker2d-v5", name="t2", failed=0, diverged=None
):
    """A Table 2 section: ``figs`` {method: (mean, std)}, ``agg`` {pair: (p, lo, hi)},
    ``diverged`` {method: (diverged, diverged before the first evaluation)}."""
    diverged = diverged or {}
    cells = tuple(
        Table2Cell(n, env, f, f, f[1], steps, seeds, None, *diverged.get(n, (0, 0)), None)
        for n, f in figs.items()
    )
    pairs = tuple(Improvement(k, *v) for k, v in (agg or {}).items())
    return Table2Data(sweep(name, failed), cells=cells, pairs=pairs)


def test_mujoco_rules():
    same = {n: (1000.0, 0.0) for n in ("sac", "sac+biris", "sac+per")}
    v = verdicts(mujoco(same))
    assert "saturated" in v["C7"] and "saturated" in v["C8"]
    assert v["C11"].startswith("not reproduced at this budget")  # equal spreads: not lower
    figs = {"sac": (900.0, 50.0), "sac+biris": (950.0, 20.0), "sac+per": (800.0, 60.0)}
    agg = {"SAC+BIRIS vs SAC": (0.8, 0.6, 0.95), "SAC+PER vs SAC": (0.3, 0.1, 0.45)}
    v = verdicts(mujoco(figs, agg=agg))
    # TD3 was not run: no TD3 verdict; below 1M steps a verdict is one of its budget
    assert v["C7"] == "SAC+BIRIS: reproduced at this budget (5 seeds)"
    assert v["C8"].startswith("SAC+PER: reproduced at this budget (5 seeds)")
    assert verdicts(mujoco(figs, agg=agg, steps=1_000_000))["C7"] == "SAC+BIRIS: reproduced"
    assert v["C11"] == "reproduced at this budget (1/1 pairs, 5 seeds)"
    worse = verdicts(mujoco(figs | {"sac+biris": (850.0, 20.0)}, agg=agg))  # smoother, lower
    assert worse["C11"] == (
        "reproduced at this budget (1/1 pairs, 5 seeds); in 1 of the 1 "
        "lower-spread pairs the +BIRIS best return is lower too (a curve "
        "that stays low spreads less)"
    )
    tie = {"sac": (1000.0, 0.0), "sac+biris": (1000.0, 0.0), "sac+per": (800.0, 60.0)}
    v = verdicts(mujoco(tie, agg={"SAC+BIRIS vs SAC": (0.5, 0.5, 0.5)}))
    assert (
        v["C7"] == "SAC+BIRIS: not testable at this budget: both score the same in every "
        "seed (saturated)"
    )
    few = verdicts(mujoco(figs, agg=agg, seeds=2))
    assert few["C7"].startswith(
        "SAC+BIRIS: not testable at this budget: too few seeds for a CI (2, at least 5"
    )
    assert "points the claimed way" in few["C7"] and "points the claimed way" in few["C8"]
    assert few["C11"].startswith(
        "not testable at this budget: too few seeds to measure a spread (2"
    )

    rows = {r["claim"].split()[0]: r["evidence"] for r in table(mujoco(figs, agg=agg))}
    assert "failed" not in rows["C7"]
    rows = {r["claim"].split()[0]: r for r in table(mujoco(figs, agg=agg, seeds=4, failed=1))}
    assert rows["C7"]["evidence"].endswith(
        "; 1 job of the sweep failed and is not counted (the sweep's section gives the error)"
    )
    assert "too few seeds for a CI (4, at least 5" in rows["C7"]["verdict"]
    # a diverged run is not a failed job: it counts (5 seeds, a verdict) and is named
    diverged = mujoco(figs, agg=agg, diverged={"sac+biris": (2, 0)})
    rows = {r["claim"].split()[0]: r for r in table(diverged)}
    assert rows["C7"]["evidence"].endswith("; 2 runs diverged (a NaN loss), counted up to then")
    assert rows["C7"]["verdict"] == "SAC+BIRIS: reproduced at this budget (5 seeds)"
    # one that diverged before its first evaluation has no seed in the figures: named apart
    diverged = mujoco(figs, agg=agg, diverged={"sac+biris": (2, 0), "sac": (0, 1)})
    rows = {r["claim"].split()[0]: r for r in table(diverged)}
    assert rows["C7"]["evidence"].endswith(
        "; 2 runs diverged (a NaN loss), counted up to then; 1 run "
        "diverged before its first evaluation and is not counted"
    )


def abl(key, vals, steps, seeds=5, name="a", env="Ant-v5", varied=None):
    """An ablation section: ``vals`` {value of ``key``: (mean, std)}."""
    rows = tuple(
        AblationRow(
            f"{key} {k}",
            {key: k},
            "sac",
            env,
            steps,
            seeds,
            f,
            f,
            0.0,
            (0.0, 0.0),
            seeds,
            0.0,
            0,
            0,
            None,
            0,
        )
        for k, f in vals.items()
    )
    return AblationData(sweep(name), varied=varied or (key,), rows=rows)


def test_ablation_rules():
    clip = {
        -0.5: (5000.0, 300.0),
        -1.0: (5200.0, 300.0),
        -2.0: (4900.0, 250.0),
        -10.0: (1000.0, 100.0),
    }
    assert verdicts(abl("biris_beta", clip, 1_000_000))["C9"] == "reproduced"
    # the same ablation on a task of one's own
    mine = abl("biris_beta", clip, 1_000_000, env="Pendulum-v1")
    assert verdicts(mine)["C9"] == "not testable: not run"
    no_collapse = clip | {-10.0: (5000.0, 100.0)}
    assert verdicts(abl("biris_beta", no_collapse, 1_000_000))["C9"].startswith("not reproduced")
    small = verdicts(
        abl("biris_alpha", {0.01: (3000.0, 100.0), 0.1: (3100.0, 90.0)}, 30_000, seeds=3)
    )
    assert (
        small["C10"]
        == "not testable at this budget (alike at 30000 steps, but 3 seeds, at least 5)"
    )
    five = abl("biris_alpha", {0.01: (3000.0, 100.0), 0.1: (3100.0, 90.0)}, 100_000)
    assert verdicts(five)["C10"] == "reproduced at this budget (5 seeds)"
    # of two alpha sweeps the larger budget judges; a sweep varying other keys too does not
    smaller = abl("biris_alpha", {0.01: (1.0, 0.0), 0.1: (9.0, 0.0)}, 30_000, name="b")
    other = abl("biris_alpha", {0.05: (1.0, 0.0)}, 10**6, name="c")
    other = AblationData(other.sweep, ("biris_alpha", "biris_space"), other.rows)
    row = next(r for r in table(smaller, other, five) if r["claim"].startswith("C10"))
    assert row["budget"] == "sweep a: 100000 steps, 5 seeds"


def test_a_sweep_on_a_task_of_ones_own_is_not_judged_as_the_papers():
    figs = {"sac": (100.0, 1.0), "sac+biris": (200.0, 1.0)}
    agg = {"SAC+BIRIS vs SAC": (1.0, 0.9, 1.0)}
    assert verdicts(mujoco(figs, agg=agg, env="Pendulum-v1"))["C7"] == "not testable: not run"
    assert verdicts(mujoco(figs, agg=agg))["C7"].startswith("SAC+BIRIS: reproduced")
    # run, but without a CI: never "not run"
    v = verdicts(mujoco(figs))["C7"]
    assert "not run" not in v and "no CI" in v


def test_one_row_per_claim_judged_at_the_largest_budget():
    figs = {
        "sac": (900.0, 50.0),
        "sac+biris": (950.0, 20.0),
        "td3": (800.0, 60.0),
        "td3+biris": (700.0, 90.0),
    }
    agg = {"SAC+BIRIS vs SAC": (0.8, 0.6, 0.95), "TD3+BIRIS vs TD3": (0.2, 0.05, 0.4)}
    small = mujoco(figs, steps=20_000, agg=agg, seeds=10, name="a-small")  # more seeds
    large = mujoco(figs, steps=100_000, agg={"SAC+BIRIS vs SAC": (0.5, 0.2, 0.8)}, name="b-large")
    rows = table(small, large)
    assert [r["claim"].split()[0] for r in rows] == ["C7", "C9", "C10", "C11"]  # C9-10 not run
    c7 = rows[0]
    assert list(c7) == [
        "claim",
        "verdict",
        "budget",
        "evidence",
        "smaller budgets",
        "sweep",
        "details",
    ]
    assert c7["sweep"] == "b-large" and c7["budget"].startswith("sweep b-large: Walker2d-v5;")
    assert c7["verdict"].startswith("SAC+BIRIS: not testable at this budget: the CI")
    assert c7["smaller budgets"] == "a-small"
    # the smaller budget keeps its own verdicts, by the same rules
    rest = claims_by_budget(judge_claims([small, large]))
    assert [(r["claim"].split()[0], r["budget"].split(":")[0]) for r in rest] == [
        ("C7", "sweep a-small"),
        ("C11", "sweep a-small"),
    ]
    assert rest[0]["verdict"] == (
        "SAC+BIRIS: reproduced at this budget (10 seeds); "
        "TD3+BIRIS: not reproduced at this budget (10 seeds)"
    )
    alone = {r["claim"]: r["verdict"] for r in table(small)}
    assert alone[rest[0]["claim"]] == rest[0]["verdict"]
    # of two sweeps of equal steps, the one with more seeds judges; then more tasks
    more = mujoco(figs, steps=100_000, agg=agg, seeds=10, name="c-more")
    assert table(large, more)[0]["sweep"] == "c-more"


def test_the_table1_sweep_with_the_most_seeds_judges():
    def rows(seeds, wis_scale):
        out = []
        for k, task in enumerate(("5x5", "6x6", "8x8", "16x16")):
            out += [
                t1_row(task, 30, "PG+IS", k + 1.0)._replace(seeds=seeds),
                t1_row(task, 30, "PG+WIS", wis_scale * (k + 1))._replace(seeds=seeds),
            ]
        return out

    few = table1(rows(50, 2.0), "a")  # WIS larger
    many = table1(rows(200, 0.5), "b")
    by_claim = {r["claim"].split()[0]: r for r in table(few, many)}
    assert by_claim["C4"]["verdict"] == "reproduced" and by_claim["C4"]["sweep"] == "b"
    assert by_claim["C4"]["smaller budgets"] == "a" and "200 seeds" in by_claim["C4"]["budget"]
    (c4,) = [r for r in claims_by_budget(judge_claims([few, many])) if r["claim"].startswith("C4")]
    assert c4["verdict"] == "not reproduced" and "50 seeds" in c4["budget"]


def test_evidence_cells_stay_short_at_full_scale():
    """Five tasks, every method, runs that diverged and jobs that failed: each evidence
    cell still holds at most 40 words, the rest left to the claim's section."""
    from biris.agents.config import PAPER_TASKS
    from biris.report.claim import EVIDENCE_WORDS

    methods = ("sac", "sac+biris", "sac+per", "sac+per+biris")
    methods += tuple(m.replace("sac", "td3") for m in methods)
    cells = []
    for k, env in enumerate(PAPER_TASKS[:5]):
        figs = {m: (1000.0 + 100 * i + k, 10.0 + i) for i, m in enumerate(methods)}
        cells += mujoco(figs, env=env, diverged={"sac+biris": (1, 1)}).cells
    cells = [c._replace(smoothness=5.0 + i % 3) for i, c in enumerate(cells)]
    agg = {
        f"{x} vs {y}": (0.4, 0.2, 0.7)
        for a in ("SAC", "TD3")
        for x, y in ((f"{a}+BIRIS", a), (f"{a}+PER", a), (f"{a}+PER+BIRIS", f"{a}+PER"))
    }
    t2 = Table2Data(
        sweep("t2", failed=3),
        cells=tuple(cells),
        pairs=tuple(Improvement(k, *v) for k, v in agg.items()),
    )
    rows = table(t2)
    judged = [r for r in rows if not r["verdict"].startswith("not testable: not run")]
    assert {r["claim"].split()[0] for r in judged} >= {"C7", "C8", "C11"}
    for r in rows:
        assert len(r["evidence"].split()) <= EVIDENCE_WORDS, (r["claim"], r["evidence"])
    (c7,) = [r for r in rows if r["claim"].startswith("C7")]
    assert "P(SAC+BIRIS > SAC) 0.40 [0.20, 0.70]" in c7["evidence"]
    assert (
        "(each task's means, 3 failed jobs and 10 diverged runs in the Table 2 section)"
        in c7["evidence"]
    )


def test_committed_evidence_cells_stay_short():
    """The committed report's claims tables: at most 40 words in each evidence cell."""
    import re
    from pathlib import Path

    from biris.report.claim import EVIDENCE_WORDS

    md = Path(__file__).resolve().parents[2] / "docs" / "results" / "report" / "report.md"
    lines = md.read_text().splitlines()
    header = [i for i, line in enumerate(lines) if line.startswith("| claim |")]
    assert header, "no claims table in the committed report"
    checked = 0

    def cells(line):  # a cell's own "|" is written "\\|"
        return [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]

    for i in header:
        column = cells(lines[i]).index("evidence")
        for line in lines[i + 2 :]:
            if not line.startswith("|"):
                break
            cells_ = cells(line)
            assert len(cells_) == len(cells(lines[i])), line
            assert len(cells_[column].split()) <= EVIDENCE_WORDS, cells_[0]
            checked += 1
    assert checked >= 11
