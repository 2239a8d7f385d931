"""Logging for rule scripts and the CLI: messages to stderr and, for rules, to the rule's log."""

from __future__ import annotations

import contextlib
import logging
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from .errors import UserError

log = logging.getLogger("marinesnow")


def setup(logfile: str | Path | None = None, level: int = logging.INFO) -> None:
    """Send the package's log to stderr and, if given, to ``logfile`` (overwritten)."""
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if logfile is not None:
        Path(logfile).parent.mkdir(parents=True, exist_ok=True)
        handlers.append(logging.FileHandler(logfile, mode="w"))
    fmt = logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s", "%H:%M:%S")
    root = logging.getLogger("marinesnow")
    root.handlers.clear()
    for h in handlers:
        h.setFormatter(fmt)
        root.addHandler(h)
    root.setLevel(level)
    root.propagate = False


@contextlib.contextmanager
def rule(smk, name: str | None = None) -> Iterator[logging.Logger]:
    """Context for a Snakemake ``script:``: logging into ``smk.log[0]``; a :class:`UserError`
    becomes one line (stderr and the log) and exit status 2, without a traceback."""
    logfile = smk.log[0] if len(smk.log) else None
    setup(logfile)
    logger = logging.getLogger(f"marinesnow.{name or smk.rule}")
    t0 = time.perf_counter()
    try:
        yield logger
    except UserError as err:
        logger.error("%s", err)
        print(f"marinesnow: error: {err}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    logger.info("done in %.1f s", time.perf_counter() - t0)
