"""Error types shared by the library and the CLI, and the brief value formatting their messages use.

The CLI turns a :class:`ConfigError` (anything wrong in the user's input) into one line on stderr and exit
code 2; every other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import math
import reprlib
from typing import Any

import numpy as np

__all__ = ["ConfigError", "brief"]


class ConfigError(ValueError):
    """Invalid user input: a config field, a data file, a command-line value.

    The message names the offending field (``plant.den``) and, where known, the YAML line.
    """


class _BriefRepr(reprlib.Repr):
    """reprlib with the config loader's list and dict subclasses and numpy scalars treated as their bases.

    ``reprlib`` looks methods up by the type's name, so a ``LineList`` would fall back to the full ``repr``
    -- of a YAML alias bomb, gigabytes.
    """

    def repr1(self, x: Any, level: int) -> str:
        if isinstance(x, bool):
            return repr(x)
        if isinstance(x, int):
            return _int_text(x, self.maxlong)
        if isinstance(x, np.generic):
            return self.repr1(x.item(), level)
        if isinstance(x, float):
            return _float_text(x)
        if isinstance(x, dict):
            return self.repr_dict(x, level)
        if isinstance(x, list):
            return self.repr_list(x, level)
        if isinstance(x, tuple):
            return self.repr_tuple(x, level)
        return super().repr1(x, level)


def _int_text(x: int, limit: int) -> str:
    estimate = int(abs(x).bit_length() * math.log10(2)) + 1  # exact or one too many
    if estimate > 4000:  # beyond what str() converts quickly (and Python's 4300-digit guard)
        return f"an integer of about {estimate} digits"
    text = str(x)
    digits = len(text.lstrip("-"))
    return f"a {digits}-digit integer" if digits > limit else text


def _float_text(x: float) -> str:
    return repr(x) if math.isfinite(x) else str(x)


_BRIEF = _BriefRepr()
_BRIEF.maxlevel = 2
_BRIEF.maxlist = _BRIEF.maxtuple = 5
_BRIEF.maxdict = 4
_BRIEF.maxstring = 60
_BRIEF.maxlong = 40
_BRIEF.maxother = 60


def brief(value: Any) -> str:
    """A short ``repr`` of a user-given value for an error message: long strings, lists, dicts and integers
    are elided (``[1, 2, ...]``, ``a 310-digit integer``), numpy scalars print as plain numbers (``101.0``,
    not ``np.float64(101.0)``). Never costs more than a few items, whatever the value's size."""
    text = _BRIEF.repr(value)
    return text if len(text) <= BRIEF_CHARS else text[: BRIEF_CHARS - 4] + " ..."


#: the longest value text :func:`brief` returns
BRIEF_CHARS = 80
