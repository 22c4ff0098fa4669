"""docs/integrations.md stays true: each of its Python examples runs as written."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "integrations.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", DOC, flags=re.S)
OPTIONAL = ("stable_baselines3", "minari", "torch")


def test_the_guide_has_its_examples():
    assert len(BLOCKS) >= 4
    for name in ("Stable-Baselines3", "SBX", "CleanRL", "Tianshou", "Minari"):
        assert re.search(rf"^\| \[{name}", DOC, flags=re.M), name


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_example_runs(code, tmp_path, monkeypatch):
    for module in OPTIONAL:  # the extras' examples need them (CI installs both)
        if re.search(rf"^\s*(import|from) {module}\b", code, flags=re.M):
            pytest.importorskip(module)
    if "torch" in code or "stable_baselines3" in code:
        torch = pytest.importorskip("torch")
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # beside JAX's threads, torch's own pool oversubscribes
        request_cleanup = lambda: torch.set_num_threads(threads)  # noqa: E731
    else:
        request_cleanup = lambda: None  # noqa: E731
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    # a block that reads a dataset by its local id runs after the block that records it
    prelude = [b for b in BLOCKS if "create_dataset(" in b] if 'from_minari("' in code else []
    try:
        for block in [*prelude, code]:
            exec(compile(block, "docs/integrations.md", "exec"), {"__name__": "__doc__"})
    finally:
        request_cleanup()
