"""The scripts of examples/ run end to end, and print exactly what the docs show.

A doc shows an example's output as a ```bash block holding one ``python examples/...``
command followed directly by a plain ``` block: every line of that block must be a line
the command prints, to the printed digits (the examples seed everything).
"""

import functools
import os
import re
import shlex
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.xdist_group("examples")  # one worker, so the cached runs are shared
ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / "docs" / "integrations.md", ROOT / "docs" / "guide.md", ROOT / "README.md"]
SHOWN = re.compile(r"```bash\n(python examples/[^\n]+)\n```\n\n```\n(.*?)```", flags=re.S)


def shown_outputs() -> list[tuple[str, str, list[str]]]:
    """(doc, command, lines shown) for every example output the docs show."""
    return [
        (doc.name, cmd, out.strip("\n").splitlines())
        for doc in DOCS
        for cmd, out in SHOWN.findall(doc.read_text())
    ]


@functools.cache
def run(command: str) -> tuple[str, tuple[Path, ...]]:
    """The command's stdout and the TensorBoard event files it wrote under runs/ (it runs
    in a fresh folder, so that its runs/ output does not land in the repository)."""
    args = shlex.split(command)
    assert args[0] == "python" and args[1].startswith("examples/"), command
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    with tempfile.TemporaryDirectory() as cwd:
        proc = subprocess.run(
            [sys.executable, str(ROOT / args[1]), *args[2:]],
            capture_output=True,
            text=True,
            timeout=600,
            env=env,
            cwd=cwd,
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        events = tuple(Path(cwd).glob("runs/*/events.out.tfevents.*"))
        copies = []
        for path in events:  # read them before the folder goes
            copies.append((path.parent.name, path.read_bytes()))
    return proc.stdout, tuple(copies)


def scalar_tags(data: bytes) -> set[str]:
    """The scalar tags of a TensorBoard event file (TFRecords)."""
    from tensorboardX.proto.event_pb2 import Event

    tags, pos = set(), 0
    while pos < len(data):
        (n,) = struct.unpack("<Q", data[pos : pos + 8])
        event = Event.FromString(data[pos + 12 : pos + 12 + n])
        pos += 12 + n + 4
        tags |= {v.tag for v in event.summary.value}
    return tags


SAC_SMALL = (
    "python examples/sac_biris_jax.py --total-timesteps 300 --learning-starts 100 "
    "--batch-size 32 --hidden 32 --eval-episodes 2 --log-every 150"
)


def test_the_docs_show_each_examples_output():
    shown = {cmd.split()[1] for _, cmd, _ in shown_outputs()}
    assert shown == {"examples/pendulum_offline_reuse.py", "examples/sac_biris_jax.py"}
    assert SAC_SMALL in {cmd for _, cmd, _ in shown_outputs()}


@pytest.mark.parametrize(
    "doc, command, lines", shown_outputs(), ids=[c.split()[1] for _, c, _ in shown_outputs()]
)
def test_an_example_prints_what_the_docs_show(doc, command, lines):
    if "pendulum_offline_reuse" in command:
        pytest.importorskip("minari")
    printed = run(command)[0].splitlines()
    missing = [line for line in lines if line not in printed]
    assert not missing, f"{doc} shows lines `{command}` does not print: {missing}\n" + "\n".join(
        printed
    )


def test_sac_biris_jax_trains_logs_to_runs_and_reports_its_reuse_error():
    pytest.importorskip("tensorboardX")
    out, events = run(SAC_SMALL)
    lines = out.splitlines()
    logged = [line for line in lines if "biris_penalty" in line]
    assert [line.split(":")[0] for line in logged] == ["step 150", "step 300"]
    assert any("episodic return" in line for line in lines)
    assert lines[-1].startswith("reuse error ") and "mean Q(s, pi(s))" in lines[-1]
    ((name, data),) = events  # one run folder, CleanRL's name: env__exp__seed__time
    assert name.startswith("Pendulum-v1__sac_biris_jax__0__")
    tags = scalar_tags(data)
    assert {"charts/episodic_return", "losses/critic_loss", "reuse/error", "reuse/ci_low"} <= tags


def test_sac_biris_jax_another_seed_gives_other_figures():
    other = run(SAC_SMALL + " --seed 1")[0].splitlines()
    assert other[-1].startswith("reuse error ") and other[-1] != run(SAC_SMALL)[0].splitlines()[-1]


def test_pendulum_offline_reuse_records_trains_and_measures():
    pytest.importorskip("minari")
    (command,) = {c for _, c, _ in shown_outputs() if "pendulum_offline_reuse" in c}
    lines = run(command)[0].splitlines()
    assert lines[0] == "dataset: 200 episodes of 20 steps, log pi_hat logged"
    assert [line.split(":")[0] for line in lines[1:11]] == [f"run {k}" for k in range(10)]
    assert lines[-2].startswith("reuse bias, training half - J: ")
    assert lines[-1].startswith("held-out half - J: ")
