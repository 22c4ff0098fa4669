"""``biris report`` end to end: sweeps of every layout -> store -> Markdown, HTML, PNGs.

One store is built once per module (a small Table 1 cell over two seed groups, tiny SAC
runs for the Table 2 and ablation layouts, a synthetic sweep) and reported twice: from
the store file and from its CSV export.
"""

import io
import json
import re
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from biris.cli import main
from biris.experiments import Store, expand, load_sweep, run_sweep
from biris.report import build_report
from biris.report.aggregates import probability_of_improvement
from biris.report.document import anchor
from biris.report.layouts.ablation import varied_keys

# its module fixtures are built once: every test of the file on one xdist worker
pytestmark = pytest.mark.xdist_group("report")

ROOT = Path(__file__).resolve().parents[2]
TINY = dict(
    env="InvertedPendulum-v5",
    steps=200,
    warmup=64,
    batch_size=32,
    hidden=[16, 16],
    buffer_size=500,
    eval_every=100,
    eval_episodes=2,
    reuse_states=50,
)


def sweeps():
    return [
        expand(
            {
                "name": "t1",
                "kind": "minigrid",
                "layout": "table1",
                "seeds": 4,
                "seed_group": 2,
                "fixed": {"task": "MiniGrid-Empty-8x8-v0", "m": 30},
            }
        ),
        expand(
            {
                "name": "t2",
                "kind": "mujoco",
                "layout": "table2",
                "seeds": 2,
                "seed_group": 2,
                "fixed": TINY,
                "variant": [{"algo": "sac"}, {"algo": "sac", "biris_alpha": 0.05}],
            }
        ),
        expand(
            {
                "name": "clip",
                "kind": "mujoco",
                "layout": "ablation",
                "seeds": 2,
                "seed_group": 2,
                "fixed": {**TINY, "biris_alpha": 0.05},
                "grid": {"biris_beta": [-1.0, -2.0]},
            }
        ),
        # the t2 jobs again (shared ids, nothing retrained) as an ablation over BIRIS on/off
        expand(
            {
                "name": "onoff",
                "kind": "mujoco",
                "layout": "ablation",
                "seeds": 2,
                "seed_group": 2,
                "fixed": {**TINY, "algo": "sac"},
                "variant": [{"biris_alpha": 0.0}, {"biris_alpha": 0.05, "biris_beta": -1.0}],
            }
        ),
        expand({"name": "smoke", "kind": "synthetic", "seeds": 2}),
        expand(
            {
                "name": "tr",
                "kind": "minigrid",
                "layout": "tradeoff",
                "seeds": 3,
                "seed_group": 3,
                "fixed": {
                    "task": "MiniGrid-Empty-5x5-v0",
                    "recipe": "tradeoff",
                    "alphas": [0.1],
                    "step_counts": [2],
                    "lrs": [5e-5],
                },
            }
        ),
        expand(
            {
                "name": "gs",
                "kind": "minigrid",
                "layout": "grad-steps",
                "seeds": 3,
                "seed_group": 3,
                "fixed": {"task": "MiniGrid-Empty-5x5-v0", "checkpoints": [2, 5]},
            }
        ),
    ]


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    with Store(d / "r.db") as st:
        for sw in sweeps():
            out = run_sweep(sw, st, workers=1, progress=False)
            assert not out.failed, out.summary()
        st.export(d / "export")
    return d


@pytest.fixture(scope="module")
def report(store):
    """The report of the store file, built once: (its folder, the files written)."""
    out = store / "rep"
    return out, build_report(store / "r.db", out, reps=200)


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    assert data[12:16] == b"IHDR" and data[-8:-4] == b"IEND", f"{path} is truncated"
    return struct.unpack(">II", data[16:24])


def test_report_sections_tables_and_figures(report):
    out, written = report
    assert {p.name for p in written} >= {"report.md", "report.html", "summary.json"}
    md = (out / "report.md").read_text()
    for heading in (
        "Sweep `t1` (table1)",
        "Sweep `t2` (table2)",
        "Sweep `clip` (ablation)",
        "Sweep `smoke` (plain)",
        "Sweep `tr` (tradeoff)",
        "Sweep `gs` (grad-steps)",
        "rliable aggregates",
        "The paper's claims (C1-C11)",
    ):
        assert heading in md, heading
    assert "| m | method | 8x8 |" in md and "(2.04)" in md  # paper's number beside ours
    assert "SAC+BIRIS" in md and "(5797.9 ± 492.1)" not in md  # no paper value: not Table 2's tasks
    summary = json.loads((out / "summary.json").read_text())
    rows = summary["t1"]["table1_rows"]
    assert {r["method"] for r in rows} == {"PG+IS", "PG+WIS", "PG+IS+BIRIS", "PG+WIS+BIRIS"}
    assert all(r["seeds"] == 4 for r in rows)  # the two seed groups merged
    t2 = summary["t2"]["table2"]
    assert set(t2) == {"sac|InvertedPendulum-v5", "sac+biris|InvertedPendulum-v5"}
    assert t2["sac|InvertedPendulum-v5"]["seeds"] == 2
    assert set(summary["clip"]["ablation"]) == {"biris_beta -1", "biris_beta -2"}
    # tradeoff: 2 estimators x (BIRIS at alpha 0.1, fewer steps, smaller lr) vs the base
    tr = summary["tr"]["tradeoff"]
    assert len(tr["verdicts"]) == 2 and tr["comparable"] <= 2
    assert {v["verdict"] for v in tr["verdicts"]} <= {
        "BIRIS lower",
        "remedies lower",
        "no clear difference",
        "outside the remedies' range",
    }
    assert tr["wins"] + tr["losses"] + tr["unclear"] == tr["comparable"]
    assert [r["steps"] for r in summary["gs"]["grad_steps"]][:2] == [2, 5]
    assert f"of {tr['comparable']} points: BIRIS lower in {tr['wins']}" in next(
        r["details"] for r in summary["claims"] if r["claim"].startswith("C5")
    )
    assert (
        "further figures: PG+IS+BIRIS vs PG+IS: P(smaller |error|)"
        in (out / "report.md").read_text()
    )
    # two seed groups per cell: each figure per group, and the behaviour's J per group
    spread = summary["t1"]["seed_sets"]
    assert {r["method"] for r in spread} == {
        "PG+IS",
        "PG+WIS",
        "PG+IS+BIRIS",
        "PG+WIS+BIRIS",
        "J(pi_hat)",
    }
    assert all(len([k for k in r if k.startswith("seeds ")]) == 2 for r in spread)
    assert "### Between seed groups" in md
    figures = sorted((out / "figures").glob("*.png"))
    # curves: one task panel of 4.2 x 3.4 inches at 120 dpi; box plots: one 3.2 x 2.8 inch
    # panel per (task, m) cell at 110 dpi
    expected = {
        "t1_boxplots.png": (352, 308),
        "t1_fig1b.png": (352, 308),
        "t2_return_mean.png": (504, 408),
        "t2_reuse_error.png": (504, 408),
        "clip_return_mean.png": (504, 408),
        "onoff_return_mean.png": (504, 408),
        "tr_tradeoff.png": (363, 660),
        "gs_grad_steps.png": (396, 660),
    }
    assert {f.name: png_size(f) for f in figures} == expected
    import matplotlib.image

    img = matplotlib.image.imread(out / "figures" / "t1_boxplots.png")
    assert img.shape[:2] == tuple(reversed(png_size(out / "figures" / "t1_boxplots.png")))
    for f in figures:
        assert f"figures/{f.name}" in md


def test_report_reads_top_down_with_a_table_of_contents(report):
    """The claims first, then the paper's order (Table 1, the trade-off, gradient steps,
    Table 2, the clip ablation), then the other sweeps; a contents list links every
    section, in the Markdown (GitHub's anchors) and in the HTML page (ids)."""
    out = report[0]
    md = (out / "report.md").read_text()
    order = ["The paper's claims (C1-C11)"] + [
        f"Sweep `{n}` ({lay})"
        for n, lay in (
            ("t1", "table1"),
            ("tr", "tradeoff"),
            ("gs", "grad-steps"),
            ("t2", "table2"),
            ("clip", "ablation"),
            ("onoff", "ablation"),
            ("smoke", "plain"),
        )
    ]
    assert [ln[3:] for ln in md.splitlines() if ln.startswith("## ")] == order
    toc = [ln for ln in md.splitlines() if ln.startswith("- [")]
    assert toc == [f"- [{h}](#{anchor(h)})" for h in order]
    assert anchor(order[0]) == "the-papers-claims-c1-c11"
    assert anchor("Sweep `t2` (table2)") == "sweep-t2-table2"
    assert md.index(toc[-1]) < md.index("## The paper's claims")
    page = (out / "report.html").read_text()
    ids = re.findall(r'<h[23] id="([^"]+)"', page)
    assert len(ids) == len(set(ids))  # repeated headings ("rliable aggregates") get -1, -2
    hrefs = re.findall(r'<a href="#([^"]+)"', page)
    assert set(hrefs) <= set(ids) and len(hrefs) >= len(order)
    assert page.index("<nav>") < page.index('id="the-papers-claims-c1-c11"')


def test_sweeps_on_tasks_of_ones_own_come_after_the_papers():
    from biris.report.layout import SweepInfo
    from biris.report.layouts.ablation import AblationData, AblationRow
    from biris.report.layouts.table1 import Table1Data
    from biris.report.layouts.table2 import Table2Cell, Table2Data

    def info(name):
        return SweepInfo(name, {}, {}, 10)

    def t2(name, env, steps):
        cell = Table2Cell("sac", env, (1.0, 0.0), (1.0, 0.0), 0.0, steps, 5, None, 0, 0, None)
        return Table2Data(info(name), cells=(cell,))

    def clip(name, env):
        fig = (1.0, 0.0)
        row = AblationRow(
            "b",
            {"biris_beta": -1.0},
            "sac",
            env,
            10,
            5,
            fig,
            fig,
            0.0,
            None,
            0,
            None,
            0,
            0,
            None,
            0,
        )
        return AblationData(info(name), ("biris_beta",), (row,))

    sections = [
        t2("mine", "Pendulum-v1", 10**6),
        t2("small", "Walker2d-v5", 10),
        t2("large", "Walker2d-v5", 1000),
        clip("my-clip", "Pendulum-v1"),
        clip("clip", "Ant-v5"),
        Table1Data(info("t1")),
    ]
    keys = {d.sweep.name: (*d.place(), i) for i, d in enumerate(sections)}
    assert sorted(keys, key=keys.get) == ["t1", "large", "small", "clip", "mine", "my-clip"]


def test_claims_section_gives_one_row_per_claim_and_links_its_sweep(report):
    out = report[0]
    summary = json.loads((out / "summary.json").read_text())
    claims = [r["claim"].split()[0] for r in summary["claims"]]
    assert claims == sorted(set(claims), key=lambda c: int(c[1:]))  # once each, in order
    assert list(summary["claims"][0]) == [
        "claim",
        "verdict",
        "budget",
        "evidence",
        "smaller budgets",
        "sweep",
        "details",
    ]
    md = (out / "report.md").read_text()
    assert "| claim | verdict | budget | evidence | smaller budgets |" in md
    assert "C1-C6 [`t1`](#sweep-t1-table1)" in md


def test_ablation_sets_biris_runs_against_the_same_run_without_it(store, report):
    from biris.report.mujoco import mujoco_results

    out = report[0]
    onoff = json.loads((out / "summary.json").read_text())["onoff"]["ablation"]
    # a BIRIS setting means nothing without BIRIS: shown as n/a, and the base has no P
    assert set(onoff) == {"biris_alpha 0, biris_beta n/a", "biris_alpha 0.05, biris_beta -1"}
    assert "p_vs_biris_off" not in onoff["biris_alpha 0, biris_beta n/a"]
    got = onoff["biris_alpha 0.05, biris_beta -1"]["p_vs_biris_off"]
    with Store(store / "r.db") as st:
        runs = {r.config.biris_alpha: r for r, _ in mujoco_results(st, st.jobs("onoff"))}
    best = {a: r.curves["return_mean"].max(axis=1)[:, None] for a, r in runs.items()}
    assert got["p"] == pytest.approx(probability_of_improvement(best[0.05], best[0.0]))
    assert got["ci"][0] <= got["p"] <= got["ci"][1]
    md = (out / "report.md").read_text()
    section = md[md.index("## Sweep `onoff`") : md.index("## Sweep `smoke`")]
    assert "P(> BIRIS off) [95% CI] (seeds)" in section
    assert f"{got['p']:.2f} [{got['ci'][0]:.2f}, {got['ci'][1]:.2f}] (2 vs 2)" in section
    clip = md[md.index("## Sweep `clip`") : md.index("## Sweep `onoff`")]
    assert "P(> BIRIS off)" not in clip  # no run without BIRIS there: no column


def test_report_from_the_csv_export_is_the_same(store, report):
    build_report(store / "export", store / "b", reps=200)
    a = json.loads((report[0] / "summary.json").read_text())
    b = json.loads((store / "b" / "summary.json").read_text())
    assert a == b


def test_html_is_self_contained_and_every_figure_loads_in_chromium(store, report):
    out = report[0]
    html = (out / "report.html").read_text()
    n = len(list((out / "figures").glob("*.png")))
    assert html.count("data:image/png;base64,") == n and "http" not in html.split("<body")[1]
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("no chromium on PATH (.ci/run installs Debian's chromium)")
    cmd = [
        chromium,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={store / 'chromium-profile'}",
        "--virtual-time-budget=5000",
        "--dump-dom",
        (out / "report.html").as_uri(),
    ]
    dom = subprocess.run(cmd, capture_output=True, text=True, timeout=120).stdout
    assert f'data-figures="{n}/{n}"' in dom, dom[:300]


def test_report_command_and_bad_source(store, tmp_path, capsys):
    assert (
        main(["report", str(store / "export"), "--out", str(tmp_path / "r"), "--reps", "100"]) == 0
    )
    assert (tmp_path / "r" / "report.html").exists()
    assert main(["report", str(tmp_path / "nope.db"), "--out", str(tmp_path / "x")]) == 2
    assert "neither a store file nor an export folder" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    assert main(["report", str(store / "export"), "--out", str(tmp_path / "y"), "--reps", "1"]) == 2
    assert not (tmp_path / "y").exists()


def test_probability_of_improvement_is_rliables():
    from rliable import metrics

    rng = np.random.default_rng(0)
    # ties included; a few runs (pairs counted directly) and many (Y's scores sorted)
    for nx, ny in ((7, 5), (40, 30)):
        x = rng.integers(0, 4, size=(nx, 3)).astype(float)
        y = rng.integers(0, 4, size=(ny, 3)).astype(float)
        assert probability_of_improvement(x, y) == pytest.approx(
            metrics.probability_of_improvement(x, y)
        )
    same = rng.normal(size=(4, 2))
    assert probability_of_improvement(same, same) == pytest.approx(0.5)


def test_iqm_is_rliables():
    from rliable import metrics

    from biris.report.aggregates import iqm

    rng = np.random.default_rng(1)
    for shape in ((5, 2), (7, 1), (200, 18)):
        x = np.round(rng.normal(size=shape), 1)  # ties included
        assert iqm(x) == pytest.approx(metrics.aggregate_iqm(x), rel=1e-12)
    assert np.isnan(iqm(np.array([[1.0, np.nan]])))


def test_bootstrap_cis_repeat_and_leave_numpys_global_state_alone():
    from biris.report.aggregates import rliable_pairs

    rng = np.random.default_rng(1)
    pairs = {"a": (rng.normal(size=(6, 3)), rng.normal(size=(6, 3)))}
    np.random.seed(123)  # noqa: NPY002
    before = np.random.random()  # noqa: NPY002
    np.random.seed(123)  # noqa: NPY002
    first = rliable_pairs(pairs, 100, 0)
    assert np.random.random() == before  # noqa: NPY002
    assert rliable_pairs(pairs, 100, 0) == first
    assert rliable_pairs(pairs, 100, 1) != first


def test_published_curve_rows_compare_at_equal_updates():
    from biris.agents import RunResult, make_config
    from biris.published import TIANSHOU_CURVES
    from biris.report.layout import SweepInfo
    from biris.report.layouts.table2 import Table2Data, _cell, _published_blocks

    def run(algo, env, warmup, eval_steps, returns):
        cfg = make_config(algo, env=env, steps=eval_steps[-1], warmup=warmup, eval_every=5000)
        curves = {"return_mean": np.asarray(returns, float)}
        return RunResult(cfg, [0, 1], list(eval_steps), curves)

    steps = [5000, 10000, 15000, 20000, 25000, 30000]
    by = {
        ("sac", "HalfCheetah-v5"): run(
            "sac", "HalfCheetah-v5", 5000, steps, [[0, 1, 2, 3, 4, 900], [0, 1, 2, 3, 4, 700]]
        ),
        # 2k warm-up, evaluations every 4k: updates 2k, 6k, ..., 18k; 10k is the last on the grid
        ("td3", "Walker2d-v5"): run(
            "td3",
            "Walker2d-v5",
            2000,
            range(4000, 20001, 4000),
            [[1, 2, 50, 4, 5], [1, 2, 30, 4, 5]],
        ),
        ("sac", "InvertedPendulum-v5"): run(
            "sac", "InvertedPendulum-v5", 5000, steps, [[0] * 6, [0] * 6]
        ),  # no published curve
    }
    cells = {k: _cell(r) for k, r in by.items()}
    assert cells[("sac", "InvertedPendulum-v5")].published is None
    data = Table2Data(SweepInfo("t", {}, {}, 10), cells=tuple(cells.values()))
    rows = _published_blocks(data)[1].rows  # task by task
    assert [(r["method"], r["task"], r["updates"], r["steps (ours)"]) for r in rows] == [
        ("SAC", "HalfCheetah-v5", 25000, 30000),
        ("TD3", "Walker2d-v5", 10000, 12000),
    ]
    hc, w2d = cells[("sac", "HalfCheetah-v5")].published, cells[("td3", "Walker2d-v5")].published
    assert hc.ours == (800.0, 100.0)
    assert hc.tianshou == TIANSHOU_CURVES[("sac", "HalfCheetah-v5")][25000]
    assert rows[0]["ours / Tianshou"] == f"{800.0 / 3365.0:.2f}"
    assert w2d.ours == (40.0, 10.0)


def test_ablation_varied_keys_from_grid_and_variants():
    spec = {
        "fixed": {"algo": "sac", "biris_clip": True},
        "grid": {"env": ["A", "B"], "seeds_only": [1]},
        "variant": [
            {"biris_space": "action"},
            {"biris_space": "pre-tanh"},
            {"biris_space": "action", "biris_clip": False},
        ],
    }
    assert varied_keys(spec) == ["env", "biris_space", "biris_clip"]
    assert varied_keys({"grid": {"biris_beta": [-1.0, -2.0]}}) == ["biris_beta"]
    assert varied_keys({"variant": [{"algo": "sac"}, {"algo": "sac"}]}) == ["label"]


def test_failed_jobs_are_listed_with_their_task_and_error(tmp_path):
    sw = expand(
        {
            "name": "div",
            "kind": "mujoco",
            "layout": "table2",
            "seeds": 2,
            "seed_group": 1,
            "fixed": {**TINY, "algo": "sac"},
        }
    )
    with Store(tmp_path / "r.db") as st:
        st.add_sweep(sw)
        st.fail(
            sw.jobs[1],
            "NonFiniteLossError: seed 1: critic_loss became nan at step 150\n"
            "Traceback (most recent call last): ...",
        )
    build_report(tmp_path / "r.db", tmp_path / "rep", reps=10)
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "2 jobs: 0 done, 1 failed, 1 not finished" in md
    assert (
        "Failed jobs: sac on InvertedPendulum-v5 seeds [1]: NonFiniteLossError: seed 1: "
        "critic_loss became nan at step 150"
    ) in md
    assert "Traceback" not in md


def test_a_sweep_registered_with_overrides_says_so(tmp_path):
    sw = load_sweep(ROOT / "sweeps" / "smoke.toml", ["seeds=1", "sleep_s=0"])
    with Store(tmp_path / "r.db") as st:
        st.add_sweep(sw)
    build_report(tmp_path / "r.db", tmp_path / "rep", reps=10)
    md = (tmp_path / "rep" / "report.md").read_text()
    assert (
        "Registered with `--set seeds=1`, `--set sleep_s=0` over the sweep file. 3 jobs: 0 done"
    ) in md


def _nan_sweep(db, name: str, env: str, seed_group: int, stream=None) -> list[dict]:
    """Run SAC, seeds 0 and 1, on a task whose reward turns NaN; the sweep's jobs (the
    progress display goes to ``stream``, if given)."""
    sw = expand(
        {
            "name": name,
            "kind": "mujoco",
            "layout": "table2",
            "seeds": 2,
            "seed_group": seed_group,
            "fixed": {**TINY, "algo": "sac", "eval_every": 50, "env": env},
        }
    )
    with Store(db) as st:
        out = run_sweep(sw, st, workers=1, progress=stream is not None, stream=stream)
        assert not out.failed, out.summary()
        return st.jobs(name)


def test_a_diverged_run_is_recorded_with_its_evaluations_and_marked(tmp_path, capsys):
    """A NaN loss (the task's reward turns NaN after 100 steps) ends a run early: the sweep
    records it as done with the evaluations before it and what diverged; status, the
    section and the claims say so, and it counts with the best return it reached."""
    jobs = _nan_sweep(tmp_path / "r.db", "nan", "BirisTestNaNReward-v0", seed_group=1)
    with Store(tmp_path / "r.db") as st:
        assert [j["status"] for j in jobs] == ["done", "done"]
        for j in jobs:
            (d,) = j["info"]["diverged"]
            assert d["seeds"] == j["seeds"]
            assert (d["seed"], d["loss"], d["value"], d["last_eval"]) == (
                j["seeds"][0],
                "critic_loss",
                "nan",
                100,
            )
            assert 100 < d["step"] < 150
            rows = st.curves(j["job_id"])
            assert {r["step"] for r in rows} == {50, 100}
            assert not st.metrics(j["job_id"])  # a training job's results are its curves
    capsys.readouterr()
    assert main(["status", str(tmp_path / "r.db")]) == 0
    status = capsys.readouterr().out
    assert "diverged: nan: sac seeds [1]: seed 1: critic_loss became nan at step" in status
    assert "evaluations to step 100 kept" in status
    assert "failed:" not in status
    build_report(tmp_path / "r.db", tmp_path / "rep", reps=10)
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "2 jobs: 2 done (2 diverged), 0 failed" in md
    assert "(2 of 2 diverged)" in md and "counts with the evaluations before that" in md
    assert (
        "Diverged runs (counted with their evaluations before it): sac on "
        "BirisTestNaNReward-v0 seeds [0]: seed 0: critic_loss became nan" in md
    )
    cell = json.loads((tmp_path / "rep" / "summary.json").read_text())["nan"]["table2"]
    cell = cell["sac|BirisTestNaNReward-v0"]
    assert cell["seeds"] == 2 and cell["diverged"] == 2


def test_one_seed_of_a_job_diverges_and_its_other_seeds_finish(tmp_path, capsys):
    """A job of two seeds where one's loss turns NaN: that seed is recorded as diverged
    with its evaluations before it, the other runs to the end with its final return."""
    shown = io.StringIO()
    (j,) = _nan_sweep(tmp_path / "r.db", "nan2", "BirisTestNaNRewardSeed1-v0", 2, shown)
    # the job's divergence event ends its line in the progress display
    assert "| done, diverged (seed 1: critic_loss became nan at step " in shown.getvalue()
    with Store(tmp_path / "r.db") as st:
        (d,) = j["info"]["diverged"]
        assert (d["seed"], d["seeds"], d["last_eval"]) == (1, [1], 100)
        rows = st.curves(j["job_id"])
        assert {r["step"] for r in rows if r["seed"] == 0} == {50, 100, 150, 200}
        assert {r["step"] for r in rows if r["seed"] == 1} == {50, 100}
    capsys.readouterr()
    assert main(["status", str(tmp_path / "r.db")]) == 0
    status = capsys.readouterr().out
    assert "diverged: nan2: sac seeds [0, 1]: seed 1: critic_loss became nan at step" in status
    build_report(tmp_path / "r.db", tmp_path / "rep", reps=10)
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "1 job: 1 done (1 diverged), 0 failed" in md and "(1 of 2 diverged)" in md
    cell = json.loads((tmp_path / "rep" / "summary.json").read_text())["nan2"]["table2"]
    assert cell["sac|BirisTestNaNRewardSeed1-v0"]["diverged"] == 1


def test_seeds_that_stopped_early_count_with_the_evaluations_they_reached():
    from biris.agents import make_config
    from biris.agents.result import RunResult
    from biris.report.mujoco import smoothness

    nan = np.nan
    r = RunResult(
        make_config("sac", warmup=5, batch_size=4),
        [0, 1],
        [10, 20, 30],
        {"return_mean": np.array([[1.0, 5.0, 3.0], [3.0, nan, nan]])},
        diverged=[{"seeds": [1]}],
    )
    assert r.complete() == ([10], pytest.approx(np.array([[1.0], [3.0]])))
    assert r.table2_figure() == (2.0, 1.0)  # only the evaluation both seeds reached
    assert r.best_per_seed() == (4.0, 1.0)  # each seed's own best: 5 and 3
    assert smoothness(r) == 1.0


def test_evaluations_before_the_warm_up_ends_do_not_count():
    """They test the untrained actor (on Ant-v5 it stands still and scores ~980, more than
    most runs there reach by 100k steps): the figures are of the evaluations after it."""
    from biris.agents import make_config
    from biris.agents.result import RunResult
    from biris.report.mujoco import smoothness

    r = RunResult(
        make_config("sac", warmup=10, batch_size=4),
        [0, 1],
        [5, 10, 20, 30],
        {"return_mean": np.array([[980.0, 970.0, 300.0, 500.0], [990.0, 960.0, 100.0, 700.0]])},
    )
    assert r.learned().tolist() == [False, False, True, True]
    assert r.complete() == ([20, 30], pytest.approx(np.array([[300.0, 500.0], [100.0, 700.0]])))
    assert r.table2_figure() == (600.0, 100.0)
    assert r.best_per_seed() == (600.0, 100.0)
    assert smoothness(r) == 100.0


def test_a_run_that_diverged_before_its_first_evaluation_is_named_not_counted(tmp_path):
    """A NaN loss before the first evaluation leaves a run with no curve: the cell counts
    the seeds that have evaluations and says how many more diverged before any; a cell
    with none at all is left out of the tables, its runs still listed."""
    from biris.experiments.kinds import JobResult

    sw = expand(
        {
            "name": "early",
            "kind": "mujoco",
            "layout": "table2",
            "seeds": 2,
            "seed_group": 1,
            "fixed": {**TINY, "eval_every": 150, "env": "BirisTestNaNReward-v0"},
            "variant": [{"algo": "sac"}, {"algo": "td3"}],
        }
    )
    with Store(tmp_path / "r.db") as st:
        out = run_sweep(sw, st, workers=1, progress=False)
        assert not out.failed, out.summary()
        for j in st.jobs("early"):  # the reward turns NaN at step 101, before step 150
            assert [d["last_eval"] for d in j["info"]["diverged"]] == [None]
            assert st.curves(j["job_id"]) == []
        # as if SAC's seed 1 had run to the end: one evaluation at step 150
        job = next(j for j in sw.jobs if j.label == "sac" and list(j.seeds) == [1])
        st.record(
            job,
            JobResult(
                metrics=[("sac", 1, "best_return", 3.0)],
                curves=[("sac", 1, "return_mean", 150, 3.0)],
            ),
        )
    build_report(tmp_path / "r.db", tmp_path / "rep", reps=10)
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "4 jobs: 4 done (3 diverged), 0 failed" in md
    assert "1 more diverged before its first evaluation" in md
    assert "td3 on BirisTestNaNReward-v0 seeds [1]: seed 1: critic_loss became nan at step " in md
    assert "no evaluation before it" in md
    cells = json.loads((tmp_path / "rep" / "summary.json").read_text())["early"]["table2"]
    assert list(cells) == ["sac|BirisTestNaNReward-v0"]
    assert cells["sac|BirisTestNaNReward-v0"]["seeds"] == 1


def test_the_markdown_report_escapes_the_text_of_a_store(tmp_path):
    """A description or a label can add no HTML, link or image to report.md (rendered by
    markdown-it as CommonMark with tables, as GitHub shows it), nor break a table."""
    import re

    from markdown_it import MarkdownIt

    hostile = (
        "<script>alert(1)</script> [click](javascript:alert(1)) ![x](http://t.test/p.png) "
        "<http://t.test> a | b"
    )
    sweep = tmp_path / "h.toml"
    sweep.write_text(
        f'name = "hostile"\nkind = "synthetic"\ndescription = "{hostile}"\n'
        f'[fixed]\nn_metrics = 1\ncurve_points = 0\n[[variant]]\nlabel = "{hostile}"\n'
    )
    store = tmp_path / "s.db"
    with Store(store) as st:
        run_sweep(load_sweep(sweep), st, workers=1, progress=False)
    build_report(store, tmp_path / "r", reps=10)
    md = (tmp_path / "r" / "report.md").read_text()
    assert hostile.split(" a |")[0] in md.replace("\\", "")  # the text is there, escaped
    html = MarkdownIt("commonmark").enable("table").render(md)
    # no link but the report's own contents (to its headings, href="#...")
    links = re.findall(r'<a href="([^"]*)"', html)
    assert "<script" not in html and "<img" not in html and links
    assert all(h.startswith("#") for h in links) and "javascript:" not in "".join(links)
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html  # shown as text, as in report.html
    for table in re.findall(r"<table>.*?</table>", html, re.S):
        rows = re.findall(r"<tr>.*?</tr>", table, re.S)
        widths = {len(re.findall(r"<t[hd]", row)) for row in rows}
        assert len(widths) == 1, "a row with more or fewer cells than its header"
