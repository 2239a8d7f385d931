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
from dataclasses import dataclass, field
from pathlib import Path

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
    with atomic_output(out) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
