"""Every public name of the library has a docstring, and every public function's and
method's says what it takes and returns (``Args:`` naming each parameter, ``Returns:``), as
rlax's do.

Public: every module of ``biris`` whose dotted path has no part starting with ``_``; in
each, the names of its ``__all__``, else those it defines without a leading ``_``; in each
public class, the methods and properties it defines without a leading ``_``. A variable's
docstring is the string written under its assignment (what pdoc shows). ``biris.cli`` is
the command line, not the library: its reference is docs/cli.md, written from the
docstrings of its options and checked by tests/test_cli_reference.py.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import pkgutil
import re
import textwrap

import pytest

import biris


def _public_modules() -> list[str]:
    names = ["biris"]
    for info in pkgutil.walk_packages(biris.__path__, "biris."):
        parts = info.name.split(".")
        if not any(p.startswith("_") for p in parts) and parts[1] != "cli":
            names.append(info.name)
    return names


def _top_level(module) -> tuple[dict[str, str], dict[str, str]]:
    """The names ``module``'s source defines at its top level (``"def"`` for a function or
    class, ``"var"`` for an assignment), and the docstrings written under assignments."""
    tree = ast.parse(inspect.getsource(module))
    kinds, docs = {}, {}
    for stmt, nxt in zip(tree.body, [*tree.body[1:], None]):
        if isinstance(stmt, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            kinds[stmt.name] = "def"
            continue
        if isinstance(stmt, ast.Assign):
            targets = [t.id for t in stmt.targets if isinstance(t, ast.Name)]
        elif isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name):
            targets = [stmt.target.id]
        else:
            continue
        kinds.update(dict.fromkeys(targets, "var"))
        doc = isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
        if doc and isinstance(nxt.value.value, str):
            docs.update(dict.fromkeys(targets, nxt.value.value))
    return kinds, docs


def _doc(obj) -> str:
    doc = (getattr(inspect.unwrap(obj), "__doc__", None) or "").strip()
    if inspect.isclass(obj) and doc.startswith(obj.__name__ + "("):
        return ""  # the signature dataclass or NamedTuple writes when none is given
    return doc


def _own_function(obj, modname: str) -> bool:
    """Whether ``obj`` is a function (or a jitted one) written in module ``modname``."""
    inner = inspect.unwrap(obj) if callable(obj) else obj
    return inspect.isfunction(inner) and inner.__module__ == modname


def _public_objects(modname: str):
    """``(qualified name, function or class or None, docstring, is_method)`` of each public
    name a module defines, its classes' public methods included (``None``: a variable)."""
    module = importlib.import_module(modname)
    kinds, var_docs = _top_level(module)
    names = getattr(module, "__all__", None)
    public = names if names is not None else [n for n in kinds if not n.startswith("_")]
    for name in sorted(n for n in public if n in kinds):  # the rest: checked where defined
        obj = getattr(module, name)
        qual = f"{modname}.{name}"
        if kinds[name] == "def":
            yield qual, obj, _doc(obj), False
            if inspect.isclass(obj):
                yield from _methods(qual, obj)
        elif _own_function(obj, modname):  # f = jax.jit(_f): the function's own docstring
            yield qual, obj, (var_docs.get(name) or _doc(obj)).strip(), False
        else:
            yield qual, None, (var_docs.get(name) or "").strip(), False


def _methods(qual: str, cls):
    fields = {f.name for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else set()
    for name, member in vars(cls).items():
        if name.startswith("_") or name in fields:
            continue
        if isinstance(member, classmethod | staticmethod):
            member = member.__func__
        if isinstance(member, property):
            yield f"{qual}.{name}", None, (member.fget.__doc__ or "").strip(), True
        elif inspect.isfunction(member) and member.__module__ == cls.__module__:
            yield f"{qual}.{name}", member, _doc(member), True  # not a library's (flax's)


PACKAGES = sorted({".".join(m.split(".")[:2]) for m in _public_modules()})  # "biris" too
CASES = [pytest.param(p, id=p) for p in PACKAGES]


def _in(package: str) -> list[str]:
    """The public modules of ``package`` (of ``biris`` itself: only its ``__init__``)."""
    if package == "biris":
        return ["biris"]
    return [m for m in _public_modules() if m == package or m.startswith(package + ".")]


@pytest.mark.parametrize("package", CASES)
def test_every_public_name_has_a_docstring(package):
    missing = [m for m in _in(package) if not (importlib.import_module(m).__doc__ or "").strip()]
    missing += [q for m in _in(package) for q, _, doc, _ in _public_objects(m) if not doc]
    assert not missing, f"{len(missing)} public names have no docstring: {', '.join(missing)}"


def _parameters(func) -> list[str]:
    try:
        sig = inspect.signature(inspect.unwrap(func))
    except (TypeError, ValueError):
        return []
    return [p for p in sig.parameters if p not in ("self", "cls")]


def _returns_value(func) -> bool:
    """Whether ``func`` returns a value: a ``return x`` or ``yield`` in its own body."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(inspect.unwrap(func))))
    except (OSError, TypeError):
        return True
    todo = list(tree.body[0].body)
    while todo:
        node = todo.pop()
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda | ast.ClassDef):
            continue  # a nested function's returns are its own
        if isinstance(node, ast.Yield | ast.YieldFrom):
            return True
        if isinstance(node, ast.Return) and node.value is not None:
            return True
        todo.extend(ast.iter_child_nodes(node))
    return False


def _section(doc: str, title: str) -> str | None:
    match = re.search(rf"^\s*{title}:\s*$(.*?)(?=^\s*[A-Z][a-z]+:\s*$|\Z)", doc, flags=re.M | re.S)
    return None if match is None else match.group(1)


def _argument_problems(qual: str, func, doc: str) -> list[str]:
    problems = []
    params = _parameters(func)
    if params:
        args = _section(doc, "Args")
        if args is None:
            problems.append(f"{qual}: no Args section")
        else:
            named = set(re.findall(r"^\s*\**(\w+)(?: \([^)]*\))?:", args, flags=re.M))
            absent = [p for p in params if p not in named]
            if absent:
                problems.append(f"{qual}: Args does not name {', '.join(absent)}")
    if _returns_value(func):
        if _section(doc, "Returns") is None and _section(doc, "Yields") is None:
            problems.append(f"{qual}: no Returns section")
    return problems


@pytest.mark.parametrize("package", CASES)
def test_every_public_function_says_what_it_takes_and_returns(package):
    problems = [
        problem
        for m in _in(package)
        for qual, obj, doc, _ in _public_objects(m)
        if obj is not None and not inspect.isclass(obj)
        for problem in _argument_problems(qual, obj, doc)
    ]
    assert not problems, f"{len(problems)} docstrings:\n" + "\n".join(problems)


def test_the_check_finds_a_missing_docstring_and_a_missing_section():
    def documented(x, y):
        """Add.

        Args:
          x: a number.
          y: another.

        Returns:
          Their sum.
        """
        return x + y

    def half(x, y):
        """Add.

        Args:
          x: a number.
        """
        return x + y

    assert _argument_problems("documented", documented, documented.__doc__) == []
    assert _argument_problems("half", half, half.__doc__) == [
        "half: Args does not name y",
        "half: no Returns section",
    ]
