"""Small HTML helpers shared by the report sections (escaping, tables, embedded images)."""

from __future__ import annotations

import base64
import html
from collections.abc import Iterable, Sequence

import cv2
import numpy as np

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0;color:#1d2733;background:#f4f6f8}
header{background:#0b3a53;color:#fff;padding:18px 32px}
header h1{margin:0;font-size:22px;font-weight:600} header p{margin:4px 0 0;opacity:.8;font-size:13px}
main{max-width:1180px;margin:0 auto;padding:8px 24px 48px}
section{background:#fff;border-radius:8px;box-shadow:0 1px 3px rgba(0,0,0,.08);margin:20px 0;padding:16px 24px}
h2{font-size:18px;margin:4px 0 12px;color:#0b3a53} h3{font-size:15px;margin:16px 0 8px}
p.note{color:#566;font-size:13px;margin:4px 0 12px}
table{border-collapse:collapse;font-size:13px;margin:8px 0}
th,td{padding:4px 10px;border-bottom:1px solid #e3e8ec;text-align:right;white-space:nowrap}
th{background:#eef3f6;font-weight:600} td.l,th.l{text-align:left}
.strip{display:flex;gap:6px;flex-wrap:wrap;margin:4px 0 14px} .strip figure{margin:0}
.strip img{display:block;border-radius:3px} figcaption{font-size:11px;color:#567;text-align:center}
code{background:#eef3f6;padding:1px 4px;border-radius:3px;font-size:12px}
"""


def esc(x: object) -> str:
    return html.escape(str(x))


def png_data_uri(image: np.ndarray, width: int | None = None) -> str:
    """An RGB uint8 image as a ``data:image/png;base64,…`` URI, resized to ``width`` if given."""
    if width is not None and image.shape[1] != width:
        h = max(1, round(image.shape[0] * width / image.shape[1]))
        image = cv2.resize(image, (width, h), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(image[:, :, ::-1]))
    if not ok:
        raise ValueError("PNG encoding failed")
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def img(uri: str, alt: str, caption: str | None = None) -> str:
    tag = f'<img src="{uri}" alt="{esc(alt)}">'
    return f"<figure>{tag}<figcaption>{esc(caption)}</figcaption></figure>" if caption else tag


def table(header: Sequence[str], rows: Iterable[Sequence[object]], left: int = 1) -> str:
    """A table; the first ``left`` columns are left-aligned (names), the rest right (numbers)."""
    def cell(tag, i, v):
        cls = ' class="l"' if i < left else ""
        return f"<{tag}{cls}>{esc(v)}</{tag}>"
    head = "".join(cell("th", i, h) for i, h in enumerate(header))
    body = "".join("<tr>" + "".join(cell("td", i, v) for i, v in enumerate(r)) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def section(title: str, body: str, anchor: str) -> str:
    return f'<section id="{esc(anchor)}"><h2>{esc(title)}</h2>{body}</section>'


def page(title: str, subtitle: str, fragments: list[str]) -> str:
    return (f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width,initial-scale=1\">"
            f"<title>{esc(title)}</title><style>{CSS}</style></head><body>"
            f"<header><h1>{esc(title)}</h1><p>{subtitle}</p></header><main>"
            + "\n".join(fragments) + "</main></body></html>\n")
