"""The exception of bad input.

``InputError`` is what every check of an argument, a file or a path that a user gave
raises, before any work starts: it names what was wrong and what is allowed. The command
line prints it as one line, ``biris: error: ...``, and exits with status 2; any other
exception is a fault of biris (or of the machine) and keeps its traceback. It subclasses
``ValueError``, so code that catches ``ValueError`` around the library's checks still works.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input (an argument, a file, a path), refused before any work."""


__all__ = ["InputError"]
