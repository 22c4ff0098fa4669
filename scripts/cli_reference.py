"""Write docs/cli.md, the command-line reference, from the typed configs of ``biris.cli``.

    python scripts/cli_reference.py            # rewrites docs/cli.md
    python scripts/cli_reference.py --check    # exit 1 if docs/cli.md is out of date

Each subcommand is a dataclass parsed by tyro (``biris.cli.Command``). This script walks
those dataclasses as tyro does: a field is an option ``--field-name`` (a positional
argument under ``tyro.conf.Positional``), a nested dataclass adds its fields (without a
prefix under ``tyro.conf.OmitArgPrefixes``), a union of ``tyro.conf.subcommand`` types is a
group of subcommands. The help of a field is its docstring. ``tests/test_cli_reference.py``
checks that the file is current and that it holds every option, default and choice that
``biris ... --help`` prints.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import sys
import textwrap
import types
import typing
from pathlib import Path

import tyro

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "cli.md"

_SUBCOMMAND = type(tyro.conf.subcommand("x"))
_ARG = type(tyro.conf.arg())
_OMIT_PREFIX = typing.get_args(tyro.conf.OmitArgPrefixes[int])[1]
_POSITIONAL = typing.get_args(tyro.conf.Positional[int])[1]
_APPEND = typing.get_args(tyro.conf.UseAppendAction[int])[1]
_SUPPRESS = typing.get_args(tyro.conf.Suppress[int])[1]
_METAVARS = {int: "INT", float: "FLOAT", str: "STR", Path: "PATH", bool: "BOOL"}


@dataclasses.dataclass
class Option:
    """One argument of a command: its flags, value type, default and help."""

    flags: list[str]
    metavar: str
    default: str
    help: str
    positional: bool = False


@dataclasses.dataclass
class Group:
    """The options of one dataclass (the command's own, or a nested config's)."""

    title: str
    about: str
    options: list[Option]


@dataclasses.dataclass
class CommandDoc:
    """A command: its path (``("theory", "theorem1")``), summary and groups or subcommands."""

    path: tuple[str, ...]
    summary: str
    groups: list[Group]
    subcommands: list[CommandDoc]


def _peel(tp) -> tuple[object, list]:
    """``tp`` without its ``Annotated`` layers, and their metadata."""
    meta: list = []
    while typing.get_origin(tp) is typing.Annotated:
        args = typing.get_args(tp)
        tp, meta = args[0], meta + list(args[1:])
    return tp, meta


def _subcommand_members(tp) -> list[tuple[str, type]] | None:
    """``[(name, dataclass), ...]`` when ``tp`` is a union of subcommands, else None."""
    if typing.get_origin(tp) not in (typing.Union, types.UnionType):
        return None
    out = []
    for member in typing.get_args(tp):
        cls, meta = _peel(member)
        names = [m.name for m in meta if isinstance(m, _SUBCOMMAND) and m.name]
        if not names or not dataclasses.is_dataclass(cls):
            return None
        out.append((names[0], cls))
    return out


def _field_docs(cls) -> dict[str, str]:
    """The docstring written under each field of ``cls`` and of its bases."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if klass is object or not dataclasses.is_dataclass(klass):
            continue
        tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        body = tree.body[0].body
        for stmt, nxt in zip(body, body[1:]):
            is_doc = (
                isinstance(stmt, ast.AnnAssign)
                and isinstance(stmt.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            )
            if is_doc:
                docs[stmt.target.id] = inspect.cleandoc(nxt.value.value)
    return docs


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _summary(cls) -> str:
    return _one_line(inspect.getdoc(cls) or "")


def _metavar(tp, meta: list) -> str:
    """A short name of the value an option takes: INT, PATH, {a,b}, FLOAT ..., or None."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        text = " or ".join(_metavar(a, []) for a in members)
        return text + " or None" if len(members) < len(typing.get_args(tp)) else text
    if typing.get_origin(tp) is typing.Literal:
        return "{" + ",".join(str(a) for a in typing.get_args(tp)) + "}"
    if typing.get_origin(tp) is tuple:
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        inner = _metavar(_peel(args[0])[0], []) if args else "STR"
        return inner if _APPEND in meta else f"{inner} ..."
    return _METAVARS.get(tp, getattr(tp, "__name__", str(tp)).upper())


def _default_text(value) -> str:
    """A default as tyro's help prints it (tuples as their values, space-separated)."""
    if isinstance(value, tuple | list):
        return " ".join(_default_text(v) for v in value)
    return str(value)


def _default(field: dataclasses.Field, meta: list) -> str:
    if _APPEND in meta:
        return "repeatable"
    if field.default is not dataclasses.MISSING:
        return _default_text(field.default)
    if field.default_factory is not dataclasses.MISSING:
        return _default_text(field.default_factory())
    return "required"


def _walk(cls, prefix: str, title: str, groups: list[Group], subs: list) -> None:
    """Add the options of dataclass ``cls`` to ``groups`` (nested configs as groups of
    their own) and its subcommand unions to ``subs``."""
    hints = typing.get_type_hints(cls, include_extras=True)
    docs = _field_docs(cls)
    group = Group(title, "" if title == "options" else _summary(cls), [])
    groups.append(group)
    for field in dataclasses.fields(cls):
        tp, meta = _peel(hints[field.name])
        if _SUPPRESS in meta:
            continue
        arg = next((m for m in meta if isinstance(m, _ARG)), None)
        name = arg.name if arg is not None and arg.name else field.name
        members = _subcommand_members(tp)
        if members is not None:
            subs.extend(members)
            continue
        if dataclasses.is_dataclass(tp):
            inner = prefix if _OMIT_PREFIX in meta else f"{prefix}{name}."
            _walk(tp, inner, f"{name} options", groups, subs)
            continue
        given = arg.help if arg is not None and arg.help else None
        help_text = _one_line(given or docs.get(field.name, ""))
        default = _default(field, meta)
        if _POSITIONAL in meta:
            label = name.upper() if default == "required" else f"[{name.upper()}]"
            group.options.append(Option([label], _metavar(tp, meta), default, help_text, True))
            continue
        flag = "--" + prefix + name.replace("_", "-")
        flags = [flag]
        if tp is bool:
            flags.append("--" + prefix + "no-" + name.replace("_", "-"))
        metavar = "flag" if tp is bool else _metavar(tp, meta)
        group.options.append(Option(flags, metavar, default, help_text))
    if not group.options:
        groups.remove(group)


def _command(name: str, cls, path: tuple[str, ...]) -> CommandDoc:
    """The ``CommandDoc`` of dataclass ``cls``, the subcommand ``name`` under ``path``."""
    groups: list[Group] = []
    subs: list[tuple[str, type]] = []
    _walk(cls, "", "options", groups, subs)
    children = [_command(n, c, (*path, name)) for n, c in subs]
    return CommandDoc((*path, name), _summary(cls), groups, children)


def command_docs() -> list[CommandDoc]:
    """Every command of ``biris.cli.Command``, its subcommands nested.

    Returns:
      One ``CommandDoc`` per subcommand, in the order of the union.
    """
    from biris.cli import Command

    return [_command(name, cls, ()) for name, cls in _subcommand_members(Command)]


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _code(text: str) -> str:
    return f"`{text}`" if text else ""


def _usage(cmd: CommandDoc) -> str:
    words = ["biris", *cmd.path]
    if cmd.subcommands:
        return " ".join(words) + " {" + ",".join(c.path[-1] for c in cmd.subcommands) + "} ..."
    positional = [o.flags[0] for g in cmd.groups for o in g.options if o.positional]
    if any(not o.positional for g in cmd.groups for o in g.options):
        words.append("[OPTIONS]")
    return " ".join(words + positional)


def _render_command(cmd: CommandDoc, lines: list[str]) -> None:
    lines += ["", f"## `{' '.join(['biris', *cmd.path])}`", "", cmd.summary, ""]
    lines += ["```text", _usage(cmd), "```"]
    if cmd.subcommands:
        lines += ["", "| subcommand | what it does |", "|---|---|"]
        lines += [
            f"| [`{c.path[-1]}`](#{_anchor(c)}) | {_cell(c.summary)} |" for c in cmd.subcommands
        ]
    for group in cmd.groups:
        positional = [o for o in group.options if o.positional]
        options = [o for o in group.options if not o.positional]
        if positional:
            lines += ["", "| argument | type | default | description |", "|---|---|---|---|"]
            lines += [
                f"| {_code(o.flags[0])} | {_cell(o.metavar)} | {_code(o.default)} | "
                f"{_cell(o.help)} |"
                for o in positional
            ]
        if options:
            about = f": {group.about}" if group.about else ""
            lines += ["", f"**{group.title}**{about}", ""]
            lines += ["| option | type | default | description |", "|---|---|---|---|"]
            lines += [
                f"| {', '.join(_code(f) for f in o.flags)} | {_cell(o.metavar)} | "
                f"{_code(o.default)} | {_cell(o.help)} |"
                for o in options
            ]
    for sub in cmd.subcommands:
        _render_command(sub, lines)


def _anchor(cmd: CommandDoc) -> str:
    """The anchor GitHub gives the heading of ``cmd`` (``biris theory theorem1``)."""
    return "-".join(["biris", *cmd.path]).lower()


def render() -> str:
    """The text of docs/cli.md.

    Returns:
      The Markdown reference of every command, option, default and choice.
    """
    commands = command_docs()
    lines = [
        "# Command-line reference",
        "",
        "Every command of `biris`, with each option, its type, default and choices. This",
        "file is generated from the typed configs of `biris.cli` by",
        "`python scripts/cli_reference.py`; `biris COMMAND --help` prints the same. A flag",
        "`--x` of type flag has the pair `--no-x`. Bad input is refused with one line,",
        "`biris: error: ...`, and exit status 2, before any work.",
        "",
        "| command | what it does |",
        "|---|---|",
    ]
    lines += [f"| [`{c.path[-1]}`](#{_anchor(c)}) | {_cell(c.summary)} |" for c in commands]
    for cmd in commands:
        _render_command(cmd, lines)
    return "\n".join(lines) + "\n"


def main() -> int:
    """Write docs/cli.md, or with ``--check`` only compare it (exit 1 when stale)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check docs/cli.md")
    args = parser.parse_args()
    text = render()
    if args.check:
        if not OUT.exists() or OUT.read_text() != text:
            print(f"{OUT} is out of date: run python scripts/cli_reference.py", file=sys.stderr)
            return 1
        return 0
    OUT.write_text(text)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
