"""The remedies and alpha-fit layouts and the claims C12-C14 on hand-made cells: every
figure is set per seed, so each verdict is known before it is computed."""

import math

import numpy as np
import pytest

import biris.report.claims  # noqa: F401  (the built-in claims, C12-C14 among them)
from biris.gridworld.alpha_fit import FLOOR, _loss, fit_alpha
from biris.gridworld.cell import CellResult, Method
from biris.gridworld.tradeoff import frontier_points, matched_verdicts
from biris.published import PAPER_TABLE1
from biris.report.claim import claims_table, judge_claims
from biris.report.document import to_markdown
from biris.report.layout import SweepInfo
from biris.report.layouts.alpha_fit import AlphaFitData, AlphaFitLayout, fitted_data
from biris.report.layouts.remedies import RemediesData, RemediesLayout, _at_alpha, _counts
from biris.report.layouts.table1 import MethodCell, Table1Data


def cell(task, points, n=40, noise=0.05, seed=0, m=30):
    """A CellResult: points maps (name, family, coef, estimator) to (improvement,
    relative bias); per seed J(pi_hat) = 0.1 and J = 0.1 + improvement, with J_hat
    carrying the bias times (1 + noise * a seed's normal draw, centred: the figure over all
    seeds is the one given)."""
    rng = np.random.default_rng(seed)
    methods = tuple(Method(name, est, coef, 1e-4, 20, fam) for name, fam, coef, est in points)
    j = np.array([np.full(n, 0.1 + imp) for imp, _ in points.values()])
    z = rng.standard_normal((len(methods), n))
    wobble = 1 + noise * (z - z.mean(axis=1, keepdims=True))
    j_hat = j * (1 + np.array([b for _, b in points.values()])[:, None] * wobble)
    zeros = np.zeros_like(j)
    return CellResult(
        task=task,
        m=m,
        seeds=tuple(range(n)),
        methods=methods,
        delta=0.05,
        j=j,
        j_hat=j_hat,
        j_hat_is=j_hat,
        j_hat_wis=j_hat,
        p_goal=zeros,
        eps1=zeros,
        eps2=zeros,
        ess=zeros + m,
        j_behavior=np.full(n, 0.1),
        buffer_return=np.full(n, 0.1),
    )


def remedies_cell(split_bias=0.0, kl=(0.02, 0.02)):
    """BIRIS at alpha 0.1 (improvement 0.02, bias 0.1) and 3 (0.001, -0.03); PPO's clip
    above it at 0.02 (its line from 0.01 to the base reads 0.3 there); the KL penalty
    below it (0.02 at 0.02); sample splitting with no improvement cost hidden."""
    return cell(
        "MiniGrid-Empty-5x5-v0",
        {
            ("IS+BIRIS a=0", "biris", 0.0, "is"): (0.03, 0.4),
            ("IS+BIRIS a=0.1", "biris", 0.1, "is"): (0.02, 0.1),
            ("IS+BIRIS a=3", "biris", 3.0, "is"): (0.001, -0.03),
            ("IS steps=1", "biris", 0.0, "is"): (0.01, 0.2),
            ("IS+PPO-clip eps=0.2", "ppo-clip", 0.2, "is"): (0.01, 0.2),
            ("IS+KL b=1", "kl", 1.0, "is"): kl,
            ("IS split", "split", 0.0, "is"): (0.005, split_bias),
        },
    )


def remedies_data(c, name="rem") -> RemediesData:
    verdicts = matched_verdicts([c], reps=300)
    counts = _counts(verdicts)
    return RemediesData(
        SweepInfo(name, {}, {"done": 1}, 300),
        m=30,
        seeds=len(c.seeds),
        lr=1e-4,
        steps=20,
        tasks=("5x5",),
        points=tuple(frontier_points([c], reps=300)),
        verdicts=tuple(verdicts),
        counts=counts,
        at_alpha=_at_alpha(verdicts, [x.family for x in counts]),
    )


def verdicts(*sections):
    return {r["claim"].split()[0]: r for r in claims_table(judge_claims(sections))}


def test_each_family_has_its_own_frontier_through_the_base():
    got = {(r["family"], r["alpha"]): r for r in matched_verdicts([remedies_cell()], reps=300)}
    assert {f for f, _ in got} == {"fewer steps", "ppo-clip", "kl", "split"}
    ppo = got[("ppo-clip", 0.1)]
    assert ppo["rel. bias (family, same improvement)"] == pytest.approx(0.3, abs=0.01)
    assert ppo["|BIRIS| - |family|"] == pytest.approx(-0.2, abs=0.01)
    assert ppo["ci_low"] < -0.2 < ppo["ci_high"] < 0 and ppo["verdict"] == "BIRIS lower"
    assert ppo["in range"] == 1.0 and got[("ppo-clip", 3.0)]["in range"] == 0.0
    assert got[("kl", 0.1)]["verdict"] == "other lower"
    # split: the line from (0.005, 0) to the base (0.03, 0.4) reads 0.24 at 0.02
    assert got[("split", 0.1)]["rel. bias (family, same improvement)"] == pytest.approx(0.24, 0.05)
    assert got[("ppo-clip", 3.0)]["verdict"] == "outside the range"
    assert math.isnan(got[("ppo-clip", 3.0)]["ci_low"])


def test_frontier_points_give_cis_and_the_cost_against_the_base():
    pts = {r["method"]: r for r in frontier_points([remedies_cell()], reps=300)}
    split = pts["IS split"]
    assert split["family"] == "split" and split["rel_bias_lo"] == split["rel_bias_hi"] == 0.0
    assert split["vs_base"] == pytest.approx(-0.025) and split["vs_base_hi"] < 0
    biris = pts["IS+BIRIS a=0.1"]
    assert biris["rel_bias_lo"] < 0.1 < biris["rel_bias_hi"]
    assert pts["IS+BIRIS a=0"]["family"] == "base" and pts["IS steps=1"]["family"] == "fewer steps"


def test_the_remedies_section_renders_its_tables_and_frontiers(tmp_path):
    data = remedies_data(remedies_cell())
    (row,) = data.at_alpha
    assert row["BIRIS a=0.1"] == pytest.approx(0.1, abs=0.01)
    assert row["ppo-clip"] == pytest.approx(0.3, abs=0.01) and row["kl"] == pytest.approx(0.02)
    assert data.count("ppo-clip").wins == 1 and data.count("ppo-clip").outside == 1
    assert data.count("truncated") is None
    blocks = RemediesLayout().render(data, tmp_path)
    assert (tmp_path / "rem_frontiers.png").stat().st_size > 0
    assert "| task | estimator | family | alpha |" in to_markdown(blocks, tmp_path)
    tables = [b.rows for b in blocks if hasattr(b, "rows")]
    families = {r["family"]: r for r in tables[0]}
    assert families["ppo-clip"]["recipes"] == "eps in 0.2"
    assert families["fewer steps"]["recipes"] == "steps=1"
    assert {r["family"] for r in tables[1]} == {"fewer steps", "ppo-clip", "kl", "split"}
    assert set(data.summary()["remedies"]) >= {"counts", "verdicts", "points", "at_alpha_rows"}


def test_claims_c12_to_c14_and_their_marks():
    v = verdicts(remedies_data(remedies_cell()))
    ours = [k for k, r in v.items() if "(ours, not the paper's)" in r["claim"]]
    assert ours == ["C12", "C13", "C14"] and "C1" not in v  # no Table 1 sweep: no row
    assert v["C12"]["verdict"] == "reproduced"  # BIRIS lower in its one comparable point
    assert v["C12"]["evidence"].startswith("of 1 BIRIS points inside the PPO clip's range")
    assert v["C13"]["verdict"] == "not reproduced"  # the KL penalty lower
    assert v["C14"]["verdict"] == "reproduced"  # bias CI at 0, improvement 0.025 lower
    assert "bias CI holds 0 in 1/1" in v["C14"]["evidence"]
    biased = verdicts(remedies_data(remedies_cell(split_bias=0.3)))
    assert biased["C14"]["verdict"] == "not reproduced"
    # a KL frontier wholly above BIRIS's improvements: nothing to compare with
    above = verdicts(remedies_data(remedies_cell(kl=(0.04, 0.5))))
    assert above["C13"]["verdict"].startswith("not testable at this budget")


def fit_cells(want, n=60, noise=0.02):
    """Two tasks x m = 30 of IS and WIS BIRIS at alpha 0, 0.1, 0.2, 0.4 whose relative
    bias is the paper's figure times ``want(task)(alpha)``."""
    cells = []
    for k, task in enumerate(("MiniGrid-Empty-5x5-v0", "MiniGrid-Empty-8x8-v0")):
        pts = {}
        for est in ("is", "wis"):
            p = PAPER_TABLE1[(task, 30, f"PG+{est.upper()}+BIRIS")]
            for a in (0.0, 0.1, 0.2, 0.4):
                key = (f"{est.upper()}+BIRIS a={a:g}", "biris", a, est)
                pts[key] = (0.02 * (1 - a), 5 * p if a == 0 else p * want(k)(a))
        cells.append(cell(task, pts, n=n, noise=noise, seed=k))
    return cells


def test_the_fit_finds_the_alpha_where_ours_are_the_papers():
    fit = fit_alpha(fit_cells(lambda k: lambda a: 0.2 / a), reps=300)
    f = fit["fits"]["all"]
    assert f["alpha"] == pytest.approx(0.2, rel=1e-9) and f["alpha_lo"] <= 0.2 <= f["alpha_hi"]
    assert f["figures"] == 4 and f["inside"] == 4 and f["inside_at_smallest"] == 0
    assert f["loss"] == pytest.approx(0.0, abs=1e-9) and not f["at_edge"]
    assert fit["fits"]["is"]["figures"] == 2
    row = fit["figures"][0]
    assert row["improvement_all"] == pytest.approx(0.016)
    assert row["improvement_alpha0"] == pytest.approx(0.02)
    # a figure at or below 0 counts as FLOOR
    assert _loss(np.array([[-0.5]]), np.array([0.1]))[0] == pytest.approx(
        math.log(FLOOR / 0.1) ** 2
    )


def alpha_fit_data(cells) -> AlphaFitData:
    return fitted_data(SweepInfo("fit", {}, {"done": 1}, 300), cells)


def table1_section():
    rows = []
    for task in ("5x5", "8x8"):
        for me, rel in (("PG+IS", 1.0), ("PG+WIS", 0.8), ("PG+IS+BIRIS", 0.5)):
            rows.append(
                MethodCell(task, 30, me, 50, rel, rel - 0.1, rel + 0.1, 0.2, 1, 2, 0.01, 1, 0.05)
            )
        rows.append(
            MethodCell(task, 30, "PG+WIS+BIRIS", 50, 0.4, 0.3, 0.5, 0.2, 1, 2, 0.01, 1, 0.05)
        )
    return Table1Data(SweepInfo("t1", {}, {"done": 1}, 10), results=tuple(rows))


def test_c5_tells_what_the_fit_shows_only_with_an_alpha_fit_sweep(tmp_path):
    t1 = table1_section()
    plain = verdicts(t1)["C5"]["details"]
    assert plain == "No tradeoff sweep in the store (fewer or smaller steps)"
    fits = alpha_fit_data(fit_cells(lambda k: lambda a: 0.2 / a))
    one = verdicts(t1, fits)["C5"]["details"]
    assert one.startswith(plain + ". One alpha gives the size of the paper's reduction by C5's")
    assert (
        "alpha = 0.200" in one
        and "inside our 95% CI in 4/4 (0 at alpha 0.1 by the same bootstrap)" in one
    )
    # half the figures want alpha 0.1, half 0.4: the best fit, 0.2, misses every one
    split = alpha_fit_data(fit_cells(lambda k: (lambda a: a / 0.1) if k else (lambda a: 0.4 / a)))
    assert not split.reproduces_size()
    none = verdicts(t1, split)["C5"]["details"]
    assert "No single alpha in [0.1, 0.4] gives the size" in none
    assert verdicts(t1, split)["C5"]["verdict"] == verdicts(t1)["C5"]["verdict"]
    blocks = AlphaFitLayout().render(fits, tmp_path)
    assert (tmp_path / "fit_alpha_fit.png").stat().st_size > 0
    md = to_markdown(blocks, tmp_path)
    assert md.startswith("**A fit made after seeing the results**")
    assert "| m | method | 5x5 | 8x8 |" in md and "**0.19 (0.19)**" in md
    assert set(fits.summary()["alpha_fit"]) >= {"fits", "figures", "curve", "floor"}
    assert AlphaFitData(SweepInfo("fit", {}, {}, 10)).summary() == {}
