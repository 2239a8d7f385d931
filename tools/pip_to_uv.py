"""Print, one per line, the ``uv pip install`` flags that make uv read the packages pip would.

uv does not read pip's configuration (``pip.conf``, ``PIP_*`` variables), so on a machine whose
pip is pointed at mirrors, local wheels or a constraints file, a plain ``uv pip install`` would
look elsewhere than pip and resolve other files. tools/bootstrap.sh runs this with the venv's
Python; it reads ``python -m pip config list`` and maps what changes where packages come from:

* ``index-url`` → ``--index-url``; ``extra-index-url`` → ``--extra-index-url``; ``find-links`` →
  ``--find-links``; ``constraint`` → ``--constraint``; ``no-index`` → ``--no-index``;
  ``cert`` → ``--native-tls`` (uv then trusts the system's certificates, as pip's ``cert`` does);
* ``--index-strategy unsafe-best-match`` whenever there is more than one place to look: pip
  takes the best version from all indexes and links together, uv by default only looks at the
  first index that has the package at all.

An option set in several places is taken as pip takes it: a ``PIP_*`` variable (``:env:``) over
the ``install`` section over ``global``. With no pip configuration it prints nothing.
"""

from __future__ import annotations

import ast
import subprocess
import sys

#: pip option -> uv flag, for the options that change where packages come from
LIST_FLAGS = {"index-url": "--index-url", "extra-index-url": "--extra-index-url",
              "find-links": "--find-links", "constraint": "--constraint"}
#: config sections by precedence, lowest first
SECTIONS = ("global", "install", ":env:")


def parse_config_list(text: str) -> dict[str, str]:
    """``pip config list`` output → option → value, the highest-precedence section winning."""
    found: dict[str, tuple[int, str]] = {}
    for line in text.splitlines():
        key, sep, raw = line.partition("=")
        section, dot, option = key.strip().rpartition(".")
        if not sep or not dot or section not in SECTIONS:
            continue
        try:
            value = ast.literal_eval(raw.strip())
        except (SyntaxError, ValueError):
            value = raw.strip().strip("'\"")
        rank = SECTIONS.index(section)
        if option not in found or rank >= found[option][0]:
            found[option] = (rank, str(value))
    return {option: value for option, (_, value) in found.items()}


def uv_flags(options: dict[str, str]) -> list[str]:
    """pip's options (as :func:`parse_config_list` gives them) → ``uv pip install`` flags."""
    flags: list[str] = []
    for option, flag in LIST_FLAGS.items():
        for value in options.get(option, "").split():  # pip splits list options on whitespace
            flags += [flag, value]
    if options.get("no-index", "").lower() in ("1", "true", "yes", "on"):
        flags.append("--no-index")
    if options.get("cert"):
        flags.append("--native-tls")
    places = sum(len(options.get(o, "").split()) for o in ("extra-index-url", "find-links"))
    if places:
        flags += ["--index-strategy", "unsafe-best-match"]
    return flags


def main() -> int:
    out = subprocess.run([sys.executable, "-m", "pip", "config", "list"], capture_output=True, text=True)
    if out.returncode != 0:
        print(f"pip_to_uv: error: 'pip config list' failed: {out.stderr.strip()}", file=sys.stderr)
        return 1
    for flag in uv_flags(parse_config_list(out.stdout)):
        print(flag)
    return 0


if __name__ == "__main__":
    sys.exit(main())
