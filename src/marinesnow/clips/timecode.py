"""Clip times: ``HH:MM:SS.mmm`` strings or plain seconds, parsed exactly.

Times are kept as :class:`fractions.Fraction` so that comparing them with frame
timestamps (``pts * time_base``, itself a Fraction in PyAV) is exact: a clip that starts
at ``00:00:07.300`` includes the frame at 7.3 s and never the one before it.
"""

from __future__ import annotations

import re
from fractions import Fraction

_HMS = re.compile(r"^(?:(?:(\d+):)?(\d{1,2}):)?(\d{1,2}(?:\.\d+)?)$")


def parse_time(value: str | int | float) -> Fraction:
    """Parse ``HH:MM:SS.mmm``, ``MM:SS.mmm``, ``SS.mmm`` or a number of seconds.

    Raises ``ValueError`` with a short reason for anything else (negative, malformed,
    minutes or seconds ≥ 60 in the colon form).
    """
    if isinstance(value, bool):
        raise ValueError(f"{value!r} is not a time")
    if isinstance(value, int):
        t = Fraction(value)
    elif isinstance(value, float):
        # Decimal text of the float, so 7.3 means 73/10 and not the binary approximation.
        t = Fraction(repr(value))
    elif isinstance(value, str):
        s = value.strip()
        if s.startswith("-") and _HMS.match(s[1:]):
            raise ValueError(f"{value!r} is negative: times count from the recording's start")
        m = _HMS.match(s)
        if not m:
            raise ValueError(f"{value!r} is not a time (use HH:MM:SS.mmm or seconds)")
        h, mi, sec = m.groups()
        if ":" in s:
            if Fraction(sec) >= 60 or (h is not None and int(mi) >= 60):
                raise ValueError(f"{value!r} is not a time (minutes and seconds must be < 60)")
        t = Fraction(int(h or 0) * 3600 + int(mi or 0) * 60) + Fraction(sec)
    else:
        raise ValueError(f"{value!r} is not a time")
    if t < 0:
        raise ValueError(f"{value!r} is negative")
    return t


def format_time(t: Fraction | float) -> str:
    """Seconds as ``HH:MM:SS.mmm`` (rounded to the millisecond)."""
    ms = round(Fraction(t) * 1000)
    h, rem = divmod(ms, 3_600_000)
    m, rem = divmod(rem, 60_000)
    s, ms = divmod(rem, 1000)
    return f"{h:02d}:{m:02d}:{s:02d}.{ms:03d}"
