"""README.md stays true: its Python example runs, and CI runs its test command."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_python_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", README, flags=re.S)
    assert blocks, "README has no Python example"
    for code in blocks:
        exec(compile(code, "README.md", "exec"), {})


def test_ci_runs_exactly_the_readme_test_command():
    setup = re.findall(r"```bash\n(.*?)```", README, flags=re.S)
    test_line = [line for block in setup for line in block.splitlines() if "pytest" in line]
    assert len(test_line) == 1
    command = test_line[0].split("&&")[-1].strip()
    ci_lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert command in ci_lines
