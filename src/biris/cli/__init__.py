"""The ``biris`` command line: one typed config per subcommand, parsed by tyro.

The command modules live here, at the edge: they parse, call the library and print.
No library package imports them.

Bad input (an ``InputError`` from the library, raised before any work starts; an
argument tyro cannot parse; a list option such as ``--tasks`` given twice) is printed
as one line and exits with status 2, with no traceback. Any other exception is a fault
and keeps its traceback (status 1). A command whose result is printed but incomplete (a
training run that stopped on a NaN loss, a sweep with failed jobs) exits with status 1.
Ctrl-C exits with status 130. When the reader of standard output goes away
(``biris ... | head``) the command stops quietly with status 141, as a Unix tool killed
by SIGPIPE does.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import types
import typing
from typing import Annotated

import tyro

from biris._format import Output
from biris.cli._help import reflow_help
from biris.cli._pipeline import CommandFailed
from biris.cli.experiments import (
    ExportCommand,
    ImportCommand,
    ReportCommand,
    StatusCommand,
    SweepCommand,
)
from biris.cli.minigrid import GradStepsCommand, Table1Command, TradeoffCommand
from biris.cli.mujoco import Ablate, Evaluate, Table2, Train
from biris.cli.theory import Bound, Theory
from biris.errors import InputError

Command = (
    Annotated[Table1Command, tyro.conf.subcommand("table1")]
    | Annotated[TradeoffCommand, tyro.conf.subcommand("tradeoff")]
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


def _flags_of_tuples(tp, out: set[str]) -> set[str]:
    """The options of the configs under ``tp`` that take several values (tuple fields)."""
    if typing.get_origin(tp) is typing.Annotated:
        return _flags_of_tuples(typing.get_args(tp)[0], out)
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        for member in typing.get_args(tp):
            _flags_of_tuples(member, out)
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
    multi = _flags_of_tuples(Command, set()) - set(REPEATABLE)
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
    cmd = tyro.cli(
        Command,
        args=args,
        prog="biris",
        description="Measure and control the Reuse Bias of off-policy RL (BIRIS, IJCAI 2023).",
        config=(tyro.conf.OmitSubcommandPrefixes,),
    )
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
