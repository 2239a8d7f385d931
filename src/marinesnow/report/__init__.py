"""results/report.html: one self-contained page built from the outputs of every stage.

Each stage that has something to show owns a module here with
``render(files: list[str], ctx: ReportContext) -> str`` returning an HTML fragment; the
report rule passes each one the files its stage registered (``REPORT_SECTIONS`` in
``workflow/rules/common.smk``). Images are embedded (base64 PNG) so the page is one file.
"""

from __future__ import annotations

import datetime as _dt
import html
import importlib
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..config import config_hash
from ..outputs import atomic_output
from ..report import provenance
from .layout import page

#: Display order of the sections; stages not listed come after, in registration order.
#: The answer first (does it help SLAM?), then the evidence, then how it was made.
ORDER = ["summary", "weights", "metrics", "enhance", "train", "dataset", "clips"]


@dataclass
class ReportContext:
    config: dict
    options: dict = field(default_factory=dict)


#: the page ends with ``<!-- CONFIG_MARK <sha256> -->``: the config it was built from
CONFIG_MARK = "marinesnow-config-sha256:"


def recorded_config_hash(path: str | Path) -> str | None:
    """The config hash a report page was built from (``None``: no page, or an older one)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 200))
            tail = f.read().decode("utf-8", "replace")
    except OSError:
        return None
    m = re.search(re.escape(CONFIG_MARK) + r" ([0-9a-f]{64})", tail)
    return m.group(1) if m else None


def build_report(sections: dict[str, list[str]], out: str | Path, config: dict,
                 options: dict | None = None) -> None:
    """Render every registered section into ``out`` (written atomically)."""
    ctx = ReportContext(config=config, options=dict(options or {}))
    names = [n for n in ORDER if n in sections] + [n for n in sections if n not in ORDER]
    fragments = []
    for name in names:
        module = importlib.import_module(f"{__name__}.{name}")
        fragments.append(module.render(list(sections[name]), ctx))
    fragments.append(provenance.render(config))
    title = ctx.options.get("title", "Marine snow removal — pipeline report")
    generated = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    text = page(title, f"Generated {html.escape(generated)}", fragments)
    text += f"\n<!-- {CONFIG_MARK} {config_hash(config)} -->\n"  # read back by recorded_config_hash
    with atomic_output(out) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
