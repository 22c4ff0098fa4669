"""``biris table1`` / ``tradeoff`` / ``grad-steps`` end to end, and their bad input."""

from __future__ import annotations

import csv

import matplotlib.image as mpimg
import numpy as np
import pytest

from biris.cli import main

T5 = "MiniGrid-Empty-5x5-v0"


def _png_ok(path, min_px=200):
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] >= min_px and img.shape[1] >= min_px


def test_table1_quick_writes_every_output(tmp_path, capsys):
    assert main(["table1", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr()
    assert "[table1-quick] 2/2 jobs done" in out.err  # the sweep's progress line
    md = (tmp_path / "report.md").read_text()
    assert "PG+WIS+BIRIS" in md and "(0.57)" in md and "(2.04)" in md and md in out.out
    rows = list(csv.DictReader((tmp_path / "table1.csv").open()))
    assert len(rows) == 8 and {r["task"] for r in rows} == {"5x5", "8x8"}
    for r in rows:
        assert 0.0 <= float(r["bound_coverage"]) <= 1.0 and float(r["mean_j"]) > 0
    _png_ok(tmp_path / "figures" / "table1-quick_boxplots.png")
    _png_ok(tmp_path / "figures" / "table1-quick_fig1b.png")
    assert not list(tmp_path.rglob("*.tmp*"))


def test_table1_resumes_from_its_store(tmp_path, capsys):
    """--store keeps the jobs: the same command again runs nothing and gives the same table."""
    argv = [
        "table1",
        "--tasks",
        T5,
        "--sizes",
        "3",
        "--seeds",
        "2",
        "--steps",
        "2",
        "--store",
        str(tmp_path / "s.db"),
        "--no-progress",
    ]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    capsys.readouterr()
    assert main([*argv, "--out", str(tmp_path / "b")]) == 0
    a, b = ((tmp_path / d / "table1.csv").read_text() for d in "ab")
    assert a == b
    assert main(["status", str(tmp_path / "s.db")]) == 0
    assert "| table1 " in capsys.readouterr().out


@pytest.mark.parametrize("flag", [["--tasks", T5], ["--sizes", "40"], ["--seeds", "3"]])
def test_quick_with_explicit_tasks_sizes_or_seeds_is_refused(flag, tmp_path, capsys):
    assert main(["table1", "--quick", *flag, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("biris: error: --quick fixes") and flag[0] in err[-1]
    assert not (tmp_path / "o").exists()


def test_tradeoff_and_grad_steps_small(tmp_path):
    argv = [
        "tradeoff",
        "--tasks",
        T5,
        "--seeds",
        "3",
        "--alphas",
        "0.1",
        "1",
        "--step-counts",
        "5",
        "--lrs",
        "5e-5",
        "--out",
        str(tmp_path / "t"),
    ]
    assert main(argv) == 0
    text = (tmp_path / "t" / "report.md").read_text()
    assert "verdict" in text
    verdicts = list(csv.DictReader((tmp_path / "t" / "tradeoff.csv").open()))
    assert {float(r["alpha"]) for r in verdicts} == {0.1, 1.0}
    assert {r["estimator"] for r in verdicts} == {"is", "wis"}
    _png_ok(tmp_path / "t" / "figures" / "tradeoff_tradeoff.png")
    argv = [
        "grad-steps",
        "--tasks",
        T5,
        "--seeds",
        "3",
        "--checkpoints",
        "5",
        "15",
        "--out",
        str(tmp_path / "g"),
    ]
    assert main(argv) == 0
    rows = list(csv.DictReader((tmp_path / "g" / "grad_steps.csv").open()))
    assert sorted({int(r["steps"]) for r in rows}) == [5, 15] and len(rows) == 8
    _png_ok(tmp_path / "g" / "figures" / "grad-steps_grad_steps.png")


def test_tradeoff_recipes_and_their_families():
    from biris.gridworld.cell import sweep_methods
    from biris.gridworld.tradeoff import _family

    methods = sweep_methods(("is",), (0.0, 0.1), (5,), (5e-5,), 1e-4, 20)
    names = [m.name for m in methods]
    assert names == ["IS+BIRIS a=0", "IS+BIRIS a=0.1", "IS steps=5", "IS lr=5e-05"]
    assert [(m.alpha, m.lr, m.steps) for m in methods] == [
        (0.0, 1e-4, 20),
        (0.1, 1e-4, 20),
        (0.0, 1e-4, 5),
        (0.0, 5e-5, 20),
    ]
    assert [_family(n) for n in names[1:]] == ["BIRIS (alpha)", "fewer steps", "smaller lr"]


@pytest.mark.parametrize(
    "argv, match",
    [
        (["table1", "--tasks", "MiniGrid-Nope-v0"], "Supported task ids"),
        (["table1", "--tasks", "MiniGrid-DoorKey-5x5-v0"], "DoorKey"),
        (["table1", "--sizes", "1"], "m must be an integer >= 2"),
        (["table1", "--seeds", "0"], "seeds must be an integer >= 1"),
        (["table1", "--alpha", "-1"], "alpha must be in"),
        (["table1", "--delta", "0"], "delta must be in"),
        (["tradeoff", "--m", "1"], "m must be an integer >= 2"),
        (["grad-steps", "--checkpoints", "0"], "checkpoint must be an integer >= 1"),
    ],
)
def test_bad_input_fails_before_work(argv, match, tmp_path, capsys):
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("biris: error:") and match in err[-1]
    assert not (tmp_path / "o").exists()  # nothing written


def _tradeoff_cell(task, points, n=40, noise=0.0, seed=0):
    """A CellResult of IS recipes: points maps a method name to (alpha, improvement,
    relative bias); per seed, J(pi_hat) = 0.1 and J = 0.1 + improvement, with J_hat
    carrying the bias times (1 + noise * a seed's normal draw)."""
    from biris.gridworld.cell import CellResult, Method

    rng = np.random.default_rng(seed)
    methods = tuple(Method(name, "is", a, 1e-4, 20) for name, (a, _, _) in points.items())
    j = np.array([np.full(n, 0.1 + imp) for _, imp, _ in points.values()])
    wobble = 1 + noise * rng.standard_normal((len(methods), n))
    j_hat = j * (1 + np.array([b for _, _, b in points.values()])[:, None] * wobble)
    zeros = np.zeros_like(j)
    return CellResult(
        task=task,
        m=30,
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
        ess=zeros + 30,
        j_behavior=np.full(n, 0.1),
        buffer_return=np.full(n, 0.1),
    )


def test_paired_verdicts_compare_within_one_task_and_estimator():
    from biris.gridworld.tradeoff import paired_verdicts

    base = {"IS+BIRIS a=0": (0.0, 0.03, 0.4), "IS steps=1": (0.0, 0.01, 0.2)}
    a = _tradeoff_cell("A", {**base, "IS+BIRIS a=0.1": (0.1, 0.02, 0.1)}, noise=0.05)
    # another task must not leak in: its remedies would put the reference at 30
    b = _tradeoff_cell("B", {"IS+BIRIS a=0": (0.0, 0.03, 9.0), "IS steps=1": (0.0, 0.015, 50)})
    (v,) = [x for x in paired_verdicts([a, b], reps=300) if x["task"] == "A"]
    assert v["rel. bias (remedies, same improvement)"] == pytest.approx(0.3, abs=0.01)
    assert v["|BIRIS| - |remedies|"] == pytest.approx(-0.2, abs=0.01)
    assert v["ci_low"] < -0.2 < v["ci_high"] < 0 and v["verdict"] == "BIRIS lower"


def test_paired_verdicts_say_when_the_seeds_do_not_separate():
    from biris.gridworld.tradeoff import paired_verdicts

    base = {"IS+BIRIS a=0": (0.0, 0.03, 0.4), "IS steps=1": (0.0, 0.01, 0.2)}
    even = _tradeoff_cell("A", {**base, "IS+BIRIS a=1": (1.0, 0.02, 0.29)}, noise=1.0)
    worse = _tradeoff_cell("A", {**base, "IS+BIRIS a=1": (1.0, 0.02, 0.6)}, noise=0.05)
    outside = _tradeoff_cell("A", {**base, "IS+BIRIS a=1": (1.0, 0.05, 0.1)})
    verdict = [paired_verdicts([c], reps=300)[0]["verdict"] for c in (even, worse, outside)]
    assert verdict == ["no clear difference", "remedies lower", "outside the remedies' range"]


def test_interpolation_per_resample_is_numpys():
    from biris.gridworld.tradeoff import _interp_columns

    rng = np.random.default_rng(3)
    xs, ys = rng.uniform(0, 1, (5, 200)), rng.normal(size=(5, 200))
    x = rng.uniform(-0.2, 1.2, 200)
    got = _interp_columns(x, xs, ys)
    for b in range(200):
        o = np.argsort(xs[:, b])
        inside = xs[:, b].min() <= x[b] <= xs[:, b].max()
        want = np.interp(x[b], xs[o, b], ys[o, b]) if inside else np.nan
        np.testing.assert_allclose(got[b], want, rtol=1e-12, atol=1e-12)


def test_random_layout_task_needs_a_layout_seed(tmp_path, capsys):
    fr = "MiniGrid-FourRooms-v0"
    assert main(["table1", "--tasks", fr, "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "layout changes between resets" in err[-1] and "--layout-seed N" in err[-1]
    argv = [
        "table1",
        "--tasks",
        fr,
        "--layout-seed",
        "0",
        "--sizes",
        "2",
        "--seeds",
        "2",
        "--steps",
        "2",
        "--out",
        str(tmp_path / "b"),
    ]
    assert main([*argv, "--no-progress"]) == 0
    rows = list(csv.DictReader((tmp_path / "b" / "table1.csv").open()))
    assert len(rows) == 4 and all(float(r["mean_j"]) > 0 for r in rows)


@pytest.mark.parametrize("command", ["table1", "tradeoff", "grad-steps"])
def test_tasks_accepted_with_and_without_a_layout_seed(command, tmp_path, capsys, monkeypatch):
    """Every job is checked before any work: DistShift1 (fixed grid and start) passes as it
    is, FourRooms only with --layout-seed, which each command passes on to its jobs."""
    import biris.cli.minigrid as cli

    swept = []
    monkeypatch.setattr(
        cli, "run_and_report", lambda sweep, **_: swept.append(sweep) or ("", {}, [])
    )
    small = ["--seeds", "2", "--out", str(tmp_path / "o")]
    fr = "MiniGrid-FourRooms-v0"
    assert main([command, "--tasks", "MiniGrid-DistShift1-v0", *small]) == 0
    assert main([command, "--tasks", fr, *small]) == 2
    assert "--layout-seed N" in capsys.readouterr().err.strip().splitlines()[-1]
    assert main([command, "--tasks", fr, "--layout-seed", "3", *small]) == 0
    assert len(swept) == 2
    assert [j.params.get("layout_seed") for j in swept[0].jobs] == [None] * len(swept[0].jobs)
    assert {j.params["layout_seed"] for j in swept[1].jobs} == {3}
