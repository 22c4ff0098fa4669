"""``--set key=value`` overrides of a sweep file: the one way a command or a user changes
a shipped sweep (``biris sweep --set``, and every experiment command's flags).

Values are TOML; ``format_override`` writes a value in the form ``apply_overrides`` reads
back unchanged.
"""

from __future__ import annotations

import json
import re
import tomllib

from biris.errors import InputError


def _parse_value(text: str):
    """A --set value: TOML syntax (numbers, booleans, lists, quoted strings) or a bare word."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def format_override(key: str, value) -> str:
    """The ``--set`` override that gives ``key`` the value ``value`` (``apply_overrides``
    reads it back as that value).

    Args:
      key: a top-level key, a parameter or ``variantN.parameter``.
      value: a bool, int, float, str or list of them.

    Returns:
      ``"key=value"``, the value in TOML.
    """

    def toml(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int | float):
            return repr(v)  # TOML reads 1e-05, inf and nan as Python writes them
        if isinstance(v, str):
            return json.dumps(v).replace("\x7f", "\\u007f")  # a TOML basic string
        if isinstance(v, list | tuple):
            return "[" + ", ".join(toml(x) for x in v) + "]"
        raise InputError(f"--set {key}: no TOML form for {v!r}")

    return f"{key}={toml(value)}"


_VARIANT_KEY = re.compile(r"variant([0-9]+)\.(.+)")


def apply_overrides(spec: dict, overrides: list[str]) -> dict:
    """``--set key=value``: a top-level key (seeds, seed_group, name) or a parameter.

    A parameter given in [grid] is replaced by the value (a list stays a grid axis, a
    single value fixes it); otherwise it goes into [fixed]. ``variantN.key`` sets the
    parameter of the N-th [[variant]] (from 1). Values are TOML.

    Args:
      spec: the parsed sweep file.
      overrides: ``key=value`` strings, applied in order (the last wins).

    Returns:
      A new spec (``spec`` is not changed).
    """
    spec = {k: (dict(v) if isinstance(v, dict) else v) for k, v in spec.items()}
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise InputError(f"--set takes key=value, got {item!r}")
        value = _parse_value(text.strip())
        variant = _VARIANT_KEY.fullmatch(key)
        if key in ("name", "seeds", "seed_group", "layout", "description"):
            spec[key] = value
        elif variant is not None:
            variants = spec.get("variant")
            n = int(variant.group(1))
            if not isinstance(variants, list) or not 1 <= n <= len(variants):
                have = len(variants) if isinstance(variants, list) else 0
                raise InputError(f"--set {key}: the sweep has {have} [[variant]] table(s)")
            if not isinstance(variants[n - 1], dict):
                raise InputError(f"--set {key}: variant {n} of the sweep is not a table")
            spec["variant"] = [dict(v) if isinstance(v, dict) else v for v in variants]
            spec["variant"][n - 1][variant.group(2)] = value
        elif key in spec.get("grid", {}):
            spec["grid"][key] = value if isinstance(value, list) else [value]
        else:
            spec.setdefault("fixed", {})[key] = value
    return spec
