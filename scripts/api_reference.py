"""Write docs/api.md, the API reference, from the public names and docstrings of biris.

    python scripts/api_reference.py            # rewrites docs/api.md
    python scripts/api_reference.py --check    # exit 1 if docs/api.md is out of date

Every subpackage's public names (its ``__all__``) are listed with their signature and the
first paragraph of their docstring; ``tests/test_docs.py`` checks the file is current.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import sys
from pathlib import Path

PACKAGES = (
    "ope",
    "regularizers",
    "theory",
    "gridworld",
    "agents",
    "buffers",
    "experiments",
    "report",
)
MODULES = (
    "biris.diagnostics",
    "biris.data",
    "biris.gridworld.cell",
    "biris.gridworld.harness",
    "biris.published",
    "biris.integrations.sb3",
    "biris.integrations.torch_forms",
)
OUT = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def _first_paragraph(obj) -> str:
    doc = inspect.getdoc(obj) or ""
    return " ".join(doc.split("\n\n")[0].split())


def _signature(obj) -> str:
    try:
        return str(inspect.signature(obj))
    except (TypeError, ValueError):
        return ""


def _entry(name: str, obj) -> str:
    if inspect.isclass(obj) or inspect.isfunction(obj):
        kind = "class" if inspect.isclass(obj) else "def"
        head = f"`{kind} {name}{_signature(obj)}`"
        text = _first_paragraph(obj)
    else:
        head = f"`{name}`"
        text = ""
    return f"- {head}" + (f"  \n  {text}" if text else "")


def _names(module) -> list[str]:
    names = getattr(module, "__all__", None)
    if names is None:
        names = [
            n
            for n, v in vars(module).items()
            if not n.startswith("_") and getattr(v, "__module__", None) == module.__name__
        ]
    return sorted(names)


def render() -> str:
    lines = [
        "# API reference",
        "",
        "Generated from the docstrings by `python scripts/api_reference.py`; every name",
        "below is importable as shown (`from biris.ope import weighted_is`), and `import",
        "biris` gives lazy access to each subpackage (`biris.ope.weighted_is`).",
    ]
    for name in [f"biris.{p}" for p in PACKAGES] + list(MODULES):
        module = importlib.import_module(name)
        lines += ["", f"## `{name}`", ""]
        summary = _first_paragraph(module)
        if summary:
            lines += [summary, ""]
        lines += [_entry(n, getattr(module, n)) for n in _names(module)]
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check docs/api.md")
    args = parser.parse_args()
    text = render()
    if args.check:
        if OUT.read_text() != text:
            print(f"{OUT} is out of date: run python scripts/api_reference.py", file=sys.stderr)
            return 1
        return 0
    OUT.write_text(text)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
