"""Errors a user can cause, reported as one clear line (file or key, then the problem)."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator


class UserError(Exception):
    """A problem with the user's input: bad config, bad file, bad range.

    ``str(err)`` is the whole message: it names the file or key and says what is wrong.
    Entry points print it on one line and exit non-zero, without a traceback.
    """

    def __init__(self, where: object, problem: str):
        self.where = str(where)
        # one line, whatever the message we were handed (a library's advice runs to several)
        problem = " ".join(line.strip() for line in str(problem).splitlines() if line.strip())
        self.problem = problem
        super().__init__(f"{self.where}: {problem}")


@contextlib.contextmanager
def exit_on_user_error(prog: str = "marinesnow") -> Iterator[None]:
    """Turn a :class:`UserError` into ``prog: error: <message>`` on stderr and exit status 2."""
    try:
        yield
    except UserError as err:
        print(f"{prog}: error: {err}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    except OSError as err:
        # what the system refuses (a read-only folder, a full disk, a missing path): the file and why
        where = err.filename if err.filename is not None else "output"
        print(f"{prog}: error: {where}: {err.strerror or err}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None
