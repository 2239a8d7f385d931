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
p.note,ul.note{color:#566;font-size:13px;margin:4px 0 12px}
table{border-collapse:collapse;font-size:13px;margin:0}
div.table{overflow-x:auto;margin:8px 0;max-width:100%}
th,td{padding:4px 10px;border-bottom:1px solid #e3e8ec;text-align:right;white-space:nowrap}
th{background:#eef3f6;font-weight:600;white-space:normal;vertical-align:bottom} td.l,th.l{text-align:left}
.strip{display:flex;gap:6px;flex-wrap:wrap;margin:4px 0 14px} .strip figure{margin:0}
.strip img{display:block;border-radius:3px} figcaption{font-size:11px;color:#567;text-align:center}
.grid{display:grid;gap:6px;margin:4px 0 14px} .grid figure{margin:0} .grid img{width:100%;display:block;border-radius:3px}
.verdict{font-size:15px;margin:6px 0 10px;padding:10px 14px;background:#eef6f0;border-left:4px solid #2e7d4f;border-radius:4px}
.verdict.bad{background:#fbefec;border-left-color:#b5452f} td.best{font-weight:700;color:#0b3a53}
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


def table(header: Sequence[str], rows: Iterable[Sequence[object]], left: int = 1,
          best: set[tuple[int, int]] = frozenset()) -> str:
    """A table; the first ``left`` columns are left-aligned (names), the rest right (numbers).
    Cells at ``(row, column)`` in ``best`` are emphasised."""
    def cell(tag, i, v, r=-1):
        cls = " ".join(c for c, on in (("l", i < left), ("best", (r, i) in best)) if on)
        attr = f' class="{cls}"' if cls else ""
        return f"<{tag}{attr}>{esc(v)}</{tag}>"
    head = "".join(cell("th", i, h) for i, h in enumerate(header))
    body = "".join("<tr>" + "".join(cell("td", i, v, j) for i, v in enumerate(r)) + "</tr>"
                   for j, r in enumerate(rows))
    # wide tables scroll inside their section instead of overflowing the page
    return f'<div class="table"><table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>'


def fmt(v: object, f: str = "{}") -> str:
    """``f.format(v)``; a dash for a missing or non-finite value."""
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "–"
    try:
        return f.format(v)
    except (ValueError, TypeError):
        return str(v)


def figure_uri(fig, width: int | None = 1000) -> str:
    """A matplotlib figure as an embedded PNG (the figure is closed)."""
    import matplotlib.pyplot as plt

    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    plt.close(fig)
    return png_data_uri(np.ascontiguousarray(rgba[..., :3]), width)


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg back end."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def smooth(values: Sequence[float], k: int) -> np.ndarray:
    """Centred running mean over ``k`` samples (shorter at the ends; NaNs ignored)."""
    v = np.asarray(values, float)
    if k <= 1 or v.size == 0:
        return v
    ok = np.isfinite(v)
    kernel = np.ones(k)
    num = np.convolve(np.where(ok, v, 0.0), kernel, mode="same")
    den = np.convolve(ok.astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.maximum(den, 1), np.nan)


def section(title: str, body: str, anchor: str) -> str:
    return f'<section id="{esc(anchor)}"><h2>{esc(title)}</h2>{body}</section>'


def page(title: str, subtitle: str, fragments: list[str]) -> str:
    return (f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width,initial-scale=1\">"
            f"<title>{esc(title)}</title><style>{CSS}</style></head><body>"
            f"<header><h1>{esc(title)}</h1><p>{subtitle}</p></header><main>"
            + "\n".join(fragments) + "</main></body></html>\n")
