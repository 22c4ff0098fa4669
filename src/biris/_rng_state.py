"""NumPy generator states as plain data (dicts of ints and strings), for checkpoints."""

from __future__ import annotations

import numpy as np

from biris.errors import InputError


def rng_state(rng: np.random.Generator | np.random.BitGenerator) -> dict:
    """The state of ``rng`` (a Generator or its BitGenerator), JSON-able."""
    bit_generator = rng.bit_generator if isinstance(rng, np.random.Generator) else rng
    return bit_generator.state


def set_rng_state(rng: np.random.Generator | np.random.BitGenerator, state, what: str) -> None:
    """Put ``rng`` into ``state`` (from ``rng_state``); ValueError naming ``what`` if the
    state is not one of this generator's kind."""
    bit_generator = rng.bit_generator if isinstance(rng, np.random.Generator) else rng
    name = type(bit_generator).__name__
    if not isinstance(state, dict) or state.get("bit_generator") != name:
        raise InputError(f"{what}: the RNG state is not a {name} state")
    try:
        bit_generator.state = state
    except (TypeError, ValueError, KeyError, OverflowError) as err:
        raise InputError(f"{what}: the RNG state is damaged ({err})") from None
