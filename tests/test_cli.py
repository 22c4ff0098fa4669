"""The command line: help for every subcommand, results, and one-line errors with exit 2."""

import subprocess
import sys

import pytest

from biris.cli import main

THEORY = ["theorem1", "theorem2", "theorem3", "example", "stability"]
TOP = ["theory", "bound", "table1", "tradeoff", "grad-steps", "train", "table2", "ablate"]


@pytest.mark.parametrize("argv", [[], *[[t] for t in TOP], *[["theory", t] for t in THEORY]])
def test_help_for_every_subcommand(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    assert "usage: biris" in capsys.readouterr().out


def test_top_level_help_lists_subcommands(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert all(t in out for t in TOP)


@pytest.mark.parametrize(
    "argv, expect",
    [
        (["theory", "theorem1", "--m", "4"], "E[J_hat(O*)] >= E[J(O*)]: holds"),
        (["theory", "theorem2", "--step-sizes", "0", "0.01"], "first-order term"),
        (
            ["theory", "theorem3", "--n", "3", "--buffers", "2000"],
            "E[J] <= eps and E[J_hat] >= M: holds",
        ),
        (["theory", "example", "--buffer-sizes", "5", "50"], "reuse error"),
        (["bound", "--m", "30", "--eps1", "0.1", "--eps2", "0.2"], "Theorem 4"),
    ],
)
def test_commands_print_tables(argv, expect, capsys):
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert expect in out and "|" in out


@pytest.mark.parametrize(
    "argv, match",
    [
        (["theory", "theorem3", "--eps", "2"], "eps must be in (0, 1), got 2"),
        (["theory", "theorem1", "--m", "0"], "m must be an integer >= 1"),
        (["theory", "theorem2", "--step-sizes", "-1"], "step size must be in"),
        (["bound", "--m", "1", "--eps1", "0", "--eps2", "0"], "m must be an integer >= 2"),
        (["bound", "--m", "5", "--eps1", "0", "--eps2", "0", "--delta", "1.5"], "delta must be in"),
        (["bound", "--m", "5", "--eps1", "0", "--eps2", "0", "--max-ratio", "2"], "give both"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, match, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("biris: error:") and match in err and "\n" not in err


def test_console_script_exit_code_and_no_traceback():
    proc = subprocess.run(
        [sys.executable, "-m", "biris.cli", "theory", "theorem3", "--eps", "-1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "eps must be in" in proc.stderr


def test_closed_stdout_stops_quietly_with_status_141():
    """`biris ... | head` must not end in a BrokenPipeError traceback."""
    cmd = [
        sys.executable,
        "-m",
        "biris.cli",
        "bound",
        "--m",
        "30",
        "--eps1",
        "0.1",
        "--eps2",
        "0.2",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc.stdout.close()  # the reader leaves before the first line is written
    status = proc.wait(timeout=120)  # what it writes to stderr fits the pipe's buffer
    err = proc.stderr.read()
    proc.stderr.close()
    assert status == 141, err
    assert err == ""


def test_parsing_arguments_imports_no_jax():
    """`biris --help` and argument errors stay fast: JAX, scipy and matplotlib load only
    when a command runs (the packages export their names lazily)."""
    heavy = ("jax", "flax", "optax", "scipy", "matplotlib", "gymnasium", "mujoco")
    code = (
        "import sys, biris.cli\n"
        "try:\n    biris.cli.main(['train', '--biris-alpha', '-1'])\nexcept SystemExit:\n    pass\n"
        f"print(' '.join(m for m in {heavy!r} if m in sys.modules))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "", f"imported at parse time: {proc.stdout.strip()}"


@pytest.mark.parametrize(
    "package",
    ["agents", "buffers", "experiments", "gridworld", "ope", "report", "theory"],
)
def test_every_lazy_export_resolves(package):
    import importlib

    mod = importlib.import_module(f"biris.{package}")
    assert mod.__all__
    for name in mod.__all__:
        assert getattr(mod, name) is not None, f"biris.{package}.{name}"


def test_a_fault_that_is_not_bad_input_keeps_its_traceback_and_exits_1(tmp_path):
    """A ValueError raised mid-run (a bug, not a check of the input) is not turned into a
    usage error: only an InputError is. It keeps its traceback and exits with status 1."""
    code = (
        "import sys\n"
        "from biris.cli.theory import Bound\n"
        "def broken(self):\n"
        "    raise ValueError('an internal fault')\n"
        "Bound.run = broken\n"
        "from biris.cli import main\n"
        "sys.exit(main(['bound', '--m', '30', '--eps1', '0.1', '--eps2', '0.2']))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 1
    assert "Traceback" in proc.stderr and "ValueError: an internal fault" in proc.stderr
    assert "biris: error" not in proc.stderr


@pytest.mark.parametrize(
    "argv",
    [
        ["table1", "--tasks", "MiniGrid-Empty-5x5-v0", "--tasks", "MiniGrid-Empty-8x8-v0"],
        ["theory", "stability", "--M", "0", "--M=1"],
        ["ablate", "clip", "--betas", "-1", "--betas", "-2"],
    ],
)
def test_a_list_option_given_twice_is_refused(argv, capsys):
    """argparse would keep the last list only, silently; --set and --forget add up."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("biris: error: --") and "is given twice" in err and "\n" not in err
