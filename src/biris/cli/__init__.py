"""The ``biris`` command line: one typed config per subcommand, parsed by tyro.

The command modules live here, at the edge: they parse, call the library and print.
No library package imports them.

Bad input (an ``InputError`` from the library, raised before any work starts; an
argument tyro cannot parse; a list option such as ``--tasks`` given twice) is printed
as one line, ``biris: error: ...``, and exits with status 2, with no traceback. A parse
error names the option, what it got and what it takes (the choices, the type), and
suggests only options of the command given; ``--help`` shows the full help. Any other
exception is a fault and keeps its traceback (status 1). A command whose result is
printed but incomplete (a training run that stopped on a NaN loss, a sweep with failed
jobs) exits with status 1. Ctrl-C exits with status 130. When the reader of standard
output goes away (``biris ... | head``) the command stops quietly with status 141, as a
Unix tool killed by SIGPIPE does.
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import os
import sys
import types
import typing
from typing import Annotated

import tyro

try:  # tyro's hook for its parse errors: private (tyro._errors), so it may be missing
    import tyro._errors as tyro_errors
except ImportError:  # then tyro prints its own framed message, still with status 2
    tyro_errors = None

from biris._format import Output
from biris.cli._help import dataclasses_under, reflow_help
from biris.cli._pipeline import CommandFailed
from biris.cli.experiments import (
    ExportCommand,
    ImportCommand,
    ReportCommand,
    StatusCommand,
    SweepCommand,
)
from biris.cli.minigrid import GradStepsCommand, RemediesCommand, Table1Command, TradeoffCommand
from biris.cli.mujoco import Ablate, Evaluate, Table2, Train
from biris.cli.theory import Bound, Theory
from biris.errors import InputError

Command = (
    Annotated[Table1Command, tyro.conf.subcommand("table1")]
    | Annotated[TradeoffCommand, tyro.conf.subcommand("tradeoff")]
    | Annotated[RemediesCommand, tyro.conf.subcommand("remedies")]
    | Annotated[GradStepsCommand, tyro.conf.subcommand("grad-steps")]
    | Annotated[Theory, tyro.conf.subcommand("theory")]
    | Annotated[Bound, tyro.conf.subcommand("bound")]
    | Annotated[Train, tyro.conf.subcommand("train")]
    | Annotated[Evaluate, tyro.conf.subcommand("evaluate")]
    | Annotated[Table2, tyro.conf.subcommand("table2")]
    | Annotated[Ablate, tyro.conf.subcommand("ablate")]
    | Annotated[SweepCommand, tyro.conf.subcommand("sweep")]
    | Annotated[StatusCommand, tyro.conf.subcommand("status")]
    | Annotated[ExportCommand, tyro.conf.subcommand("export")]
    | Annotated[ImportCommand, tyro.conf.subcommand("import")]
    | Annotated[ReportCommand, tyro.conf.subcommand("report")]
)

reflow_help(Command)  # the help of each option wraps at sentence boundaries

# options that add up when repeated (--set a=1 --set b=2)
REPEATABLE = ("--set", "--forget")


def _flags_of_tuples(tp) -> set[str]:
    """The options of the configs under ``tp`` that take several values (tuple fields)."""
    out = set()
    for cls in dataclasses_under(tp):
        hints = typing.get_type_hints(cls, include_extras=True)
        for f in dataclasses.fields(cls):
            kinds = [hints[f.name], *typing.get_args(hints[f.name])]
            if any(typing.get_origin(k) is tuple for k in kinds):
                out.add("--" + f.name.replace("_", "-"))
    return out
    if dataclasses.is_dataclass(tp):
        hints = typing.get_type_hints(tp, include_extras=True)
        for f in dataclasses.fields(tp):
            _flags_of_tuples(hints[f.name], out)
            kinds = [hints[f.name], *typing.get_args(hints[f.name])]
            if any(typing.get_origin(k) is tuple for k in kinds):
                out.add("--" + f.name.replace("_", "-"))
    return out


def repeated_option(argv: list[str]) -> str | None:
    """The first option of ``argv`` that takes several values and is given twice, but for
    those of ``REPEATABLE``: argparse would keep only the last list, silently. (A
    one-value option given twice keeps the last, as argparse does: an override.)"""
    multi = _flags_of_tuples(Command) - set(REPEATABLE)
    seen = set()
    for token in argv:
        if token == "--":
            break
        name = token.split("=", 1)[0].replace("_", "-")
        if name not in multi:
            continue
        if name in seen:
            return name
        seen.add(name)
    return None


class ParseError(Exception):
    """An argument tyro could not parse, as the one line that says so."""


def _unwrap(tp):
    """``tp`` without its ``Annotated`` markers, and the markers."""
    marks = []
    while typing.get_origin(tp) is typing.Annotated:
        tp, *more = typing.get_args(tp)
        marks += more
    return tp, marks


def subcommands(tp) -> dict[str, type]:
    """The commands of a union of ``Annotated[Config, tyro.conf.subcommand(name)]``."""
    tp, _ = _unwrap(tp)
    out = {}
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        for member in typing.get_args(tp):
            cls, marks = _unwrap(member)
            names = [getattr(m, "name", None) for m in marks]
            name = next((n for n in names if isinstance(n, str)), None)
            if name is not None and dataclasses.is_dataclass(cls):
                out[name] = cls
    return out


def command_path(argv: list[str]) -> tuple[list[str], type | None, dict[str, type]]:
    """The command ``argv`` names (e.g. ``["theory", "stability"]``), its config class
    (None: no command named yet) and the commands still to choose under it (empty for a
    command that takes options)."""
    path, cls, choices = [], None, subcommands(Command)
    for token in argv:
        if token == "--":
            break
        if token in choices:
            path.append(token)
            cls = choices[token]
            hints = typing.get_type_hints(cls, include_extras=True)
            choices = {}
            for f in dataclasses.fields(cls):
                choices.update(subcommands(hints[f.name]))
    return path, cls, choices


def option_names(cls) -> list[str]:
    """Every option of a command's config (nested configs flattened, as the command line
    shows them; ``--no-x`` for a flag ``--x``), but its positional arguments."""
    out = ["-h", "--help"]
    hints = typing.get_type_hints(cls, include_extras=True)
    for f in dataclasses.fields(cls):
        tp, marks = _unwrap(hints[f.name])
        if subcommands(tp) or any(m is tyro.conf.Positional for m in marks):
            continue
        if dataclasses.is_dataclass(tp):
            out += [o for o in option_names(tp) if o not in ("-h", "--help")]
            continue
        flag = "--" + f.name.replace("_", "-")
        out += [flag, "--no-" + flag[2:]] if tp is bool else [flag]
    return out


_TYPE_WORDS = {
    "INT": "an integer",
    "FLOAT": "a number",
    "STR": "a string",
    "PATH": "a path",
    "{None}": "None",
    "{True,False}": "True or False",
}


def _takes(metavar) -> str:
    """What a tyro metavar (``INT``, ``{None}|INT``, ``[FLOAT [FLOAT ...]]``,
    ``{csv,parquet}``) takes, in words."""

    def one(part: str) -> str:
        if part.startswith("{[") and part.endswith("]}"):  # a list, one of the union's types
            return one(part[1:-1])
        if part.startswith("[") and part.endswith("...]]"):  # a list of one type
            word = one(part[1:].split(" ", 1)[0])
            return word.removeprefix("an ").removeprefix("a ") + "s"
        if part.startswith("{") and part.endswith("}") and part not in _TYPE_WORDS:
            return "one of " + ", ".join(part[1:-1].split(","))
        return _TYPE_WORDS.get(part, part)

    parts = str(metavar or "").split("|")
    return " or ".join(one(p) for p in sorted(parts, key=lambda p: p == "{None}"))  # None last


def _given(argv: list[str], flags) -> str:
    """The values ``argv`` gave the option ``flags`` (its last occurrence)."""
    for i in range(len(argv) - 1, -1, -1):
        name, eq, value = argv[i].partition("=")
        if name in flags:
            if eq:
                return value
            values = []
            for token in argv[i + 1 :]:
                if token.startswith("--"):
                    break
                values.append(token)
            return " ".join(values)
    return ""


def parse_error_line(event, argv: list[str]) -> str:
    """The one line that says what is wrong with ``argv``, for a parse error of tyro's.

    Args:
      event: the ``tyro._errors.ParseErrorEvent`` tyro reports.
      argv: the arguments given.

    Returns:
      The line, without its ``biris: error: `` prefix.
    """
    path, cls, choices = command_path(argv)
    prog = " ".join(["biris", *path])
    more = f"; see {prog} --help"
    arg = getattr(event, "argument", None)
    name = None
    if arg is not None:
        flags = list(arg.lowered.name_or_flags)
        name = arg.display_name().upper() if arg.is_positional() else "/".join(flags)
    if isinstance(event, tyro_errors.InvalidChoice):
        return f"{name} must be one of {', '.join(map(str, event.choices))}, got {event.value!r}"
    if isinstance(event, tyro_errors.InstantiationFailure):
        if arg is None:
            return f"{prog}: {event.message.splitlines()[0]}{more}"
        got = _given(argv, flags) if not arg.is_positional() else ""
        got_text = f", got {got!r}" if got else ""
        return f"{name} takes {_takes(arg.lowered.metavar)}{got_text}"
    if isinstance(event, tyro_errors.BadValue):
        if event.reason == "fixed":
            return f"{name} takes no value, got {event.offending_value!r}"
        return f"{name} needs a value: {_takes(arg.lowered.metavar)}"
    if isinstance(event, tyro_errors.MissingArgs):
        missing = [
            a.arg.display_name().upper() if a.arg.is_positional() else a.arg.display_name()
            for a in event.missing_arguments
        ]
        return f"{prog} needs {', '.join(missing)}{more}"
    if isinstance(event, tyro_errors.MissingSubcommand):
        names = list(event.subcommand_spec.parser_from_name)
        return f"{prog} needs a command, one of: {', '.join(names)}{more}"
    if isinstance(event, tyro_errors.UnrecognizedArgs):
        tokens = list(event.tokens)
        first = f"; give one of {', '.join(choices)} first" if choices else ""
        option = next((t for t in tokens if t.startswith("-")), None)
        if option is not None:
            option = option.split("=", 1)[0]
            known = option_names(cls) if cls is not None and not choices else ["--help"]
            hint = difflib.get_close_matches(option, known, n=1, cutoff=0.6)
            hint_text = f" (did you mean {hint[0]}?)" if hint else ""
            return f"{prog} has no option {option}{hint_text}{first}{more}"
        word = tokens[0] if tokens else ""
        if choices:
            hint = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
            hint_text = f" (did you mean {hint[0]!r}?)" if hint else ""
            of = f" of {prog}" if path else ""
            return f"unknown command {word!r}{of}{hint_text}; the commands are {', '.join(choices)}"
        flag = next((t.split("=", 1)[0] for t in argv if t.endswith(f"={word}")), None)
        if flag is not None and flag.startswith("--"):  # --flag=value for a flag
            return f"{flag} takes no value, got {word!r}"
        return f"{prog} takes no argument {word!r} here{more}"
    return f"{prog}: the arguments cannot be parsed ({type(event).__name__}){more}"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else list(argv)
    twice = repeated_option(args)
    if twice is not None:
        print(
            f"biris: error: {twice} is given twice; give its values after one {twice} "
            f"(only {' and '.join(REPEATABLE)} add up when repeated)",
            file=sys.stderr,
        )
        return 2

    def one_line(event) -> None:  # tyro's hook: raised before it prints its framed box
        try:
            line = parse_error_line(event, args)
        except Exception:  # a kind of event not foreseen: still one line, no traceback
            line = f"the arguments cannot be parsed ({type(event).__name__}); see biris --help"
        raise ParseError(line)

    hook = getattr(tyro_errors, "on_parse_error", None)
    try:
        with hook(one_line) if hook is not None else contextlib.nullcontext():
            cmd = tyro.cli(
                Command,
                args=args,
                prog="biris",
                description=(
                    "Measure and control the Reuse Bias of off-policy RL (BIRIS, IJCAI 2023)."
                ),
                config=(tyro.conf.OmitSubcommandPrefixes,),
            )
    except ParseError as err:
        print(f"biris: error: {err}", file=sys.stderr)
        return 2
    try:
        out = cmd.run()
        if isinstance(out, Output):
            print(out.text, flush=True)
            return out.status
        if out:
            print(out, flush=True)
        return 0
    except InputError as err:
        print(f"biris: error: {err}", file=sys.stderr)
        return 2
    except CommandFailed as err:  # e.g. jobs of a sweep failed: said, not a traceback
        print(f"biris: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM during a sweep: no traceback
        print("biris: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # Python's documented recipe: point stdout at /dev/null, or the flush at exit
        # raises a second time and prints "Exception ignored ... BrokenPipeError".
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
