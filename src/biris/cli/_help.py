"""Help texts that wrap at sentence boundaries, not where the source's lines end.

tyro takes an option's help from the docstring under its field, and keeps each line
break of an indented docstring: a text wrapped at 100 columns in the source then breaks
mid-phrase on the terminal ("a bar on a" / "terminal"). ``reflow_help(Command)`` gives
every field of the command's configs its docstring as help (tyro reads a field's
``metadata["help"]`` before its docstring) with the lines of each sentence joined: the
terminal wraps a sentence at its width, and each sentence, paragraph and list item
starts on a line of its own.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import re
import textwrap
import types
import typing

# a period that does not end a sentence: after these words, or a single letter
_ABBREVIATIONS = {"e.g", "i.e", "cf", "vs", "sec", "eq", "fig", "app", "approx", "etc"}


def _ends_sentence(text: str) -> bool:
    word = text.rsplit(None, 1)[-1].rstrip(".").lower() if text.strip() else ""
    return text.endswith((".", "?", "!")) and len(word) > 1 and word not in _ABBREVIATIONS


def reflow(text: str) -> str:
    """``text`` with its line breaks inside each sentence joined by spaces; a break
    between sentences, before a list item ("- ", "* ") and a blank line between
    paragraphs stay.

    Args:
      text: a docstring, indented or not.

    Returns:
      The help text.
    """
    paragraphs = re.split(r"\n\s*\n", inspect.cleandoc(text))
    out = []
    for paragraph in paragraphs:
        lines = [line.strip() for line in paragraph.splitlines() if line.strip()]
        joined = ""
        for line in lines:
            if joined:
                joined += "\n" if line.startswith(("- ", "* ")) else " "
            joined += line
        sentences = re.split(r"(?<=[.?!]) +(?=[A-Z(`])", joined)
        merged = [sentences[0]]
        for sentence in sentences[1:]:  # rejoin what split after an abbreviation
            if _ends_sentence(merged[-1]):
                merged.append(sentence)
            else:
                merged[-1] += " " + sentence
        out.append("\n".join(merged))
    return "\n\n".join(out)


def field_docstrings(cls: type) -> dict[str, str]:
    """The docstrings written under the fields of dataclass ``cls`` (not its bases).

    Args:
      cls: a class whose source is available.

    Returns:
      ``{field name: docstring}`` for each field followed by a string literal.
    """
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    body = next(n for n in ast.parse(source).body if isinstance(n, ast.ClassDef)).body
    out = {}
    for node, after in zip(body, body[1:]):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            out[node.target.id] = after.value.value
    return out


def dataclasses_under(tp, out: list | None = None) -> list:
    """The dataclasses a command type holds: itself, the members of a union (annotated or
    not) and, in turn, those of their fields' types, each once, in the order found.

    Args:
      tp: the type ``tyro.cli`` parses, or a field's type.
      out: the list to append to (a new one by default).

    Returns:
      ``out``.
    """
    out = [] if out is None else out
    if typing.get_origin(tp) is typing.Annotated:
        return dataclasses_under(typing.get_args(tp)[0], out)
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        for member in typing.get_args(tp):
            dataclasses_under(member, out)
        return out
    if dataclasses.is_dataclass(tp) and tp not in out:
        out.append(tp)
        hints = typing.get_type_hints(tp, include_extras=True)
        for f in dataclasses.fields(tp):
            dataclasses_under(hints[f.name], out)
    return out


def reflow_help(command) -> None:
    """Set the help of every field of the configs under ``command`` (a dataclass, or a
    union of annotated ones) to its reflowed docstring, where it has one and no help of
    its own.

    Args:
      command: the type ``tyro.cli`` parses.
    """
    for cls in dataclasses_under(command, []):
        docs: dict[str, str] = {}
        for base in reversed(cls.__mro__):  # a subclass's docstring over its base's
            if dataclasses.is_dataclass(base):
                docs.update(field_docstrings(base))
        for f in dataclasses.fields(cls):
            if f.name in docs and "help" not in f.metadata:
                f.metadata = types.MappingProxyType({**f.metadata, "help": reflow(docs[f.name])})
