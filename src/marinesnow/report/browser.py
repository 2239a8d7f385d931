"""Open the report in headless Chromium (Debian's ``chromium``, driven by Playwright) and say
what a reader would see broken: images that did not load, console errors, page errors, failed
requests. Used by the tests; ``python -m marinesnow.report.browser report.html shot.png`` too.
"""

from __future__ import annotations

import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

#: The flags a closed network needs (no background connections, no first-run work).
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@dataclass
class PageCheck:
    images: int = 0
    missing_images: list[str] = field(default_factory=list)
    console_errors: list[str] = field(default_factory=list)
    page_errors: list[str] = field(default_factory=list)
    failed_requests: list[str] = field(default_factory=list)
    overflow_px: int = 0  # how far the page is wider than the window (0: no horizontal scroll)

    @property
    def problems(self) -> list[str]:
        return ([f"image not loaded: {s}" for s in self.missing_images]
                + [f"console error: {s}" for s in self.console_errors]
                + [f"page error: {s}" for s in self.page_errors]
                + [f"request failed: {s}" for s in self.failed_requests]
                + ([f"page is {self.overflow_px} px wider than the window"] if self.overflow_px > 0 else []))


def find_chromium() -> str | None:
    return next((p for p in (shutil.which("chromium"), shutil.which("chromium-browser"), "/usr/bin/chromium")
                 if p and Path(p).exists()), None)


def check_page(page_path: str | Path, screenshot: str | Path | None = None, width: int = 1280,
               chromium: str | None = None) -> PageCheck:
    """Load ``page_path`` (a local HTML file) and report what is broken; optionally save a
    full-page screenshot (PNG)."""
    from playwright.sync_api import sync_playwright

    chromium = chromium or find_chromium()
    if chromium is None:
        raise FileNotFoundError("no chromium executable (Debian: apt-get install chromium)")
    url = Path(page_path).resolve().as_uri()
    out = PageCheck()
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": width, "height": 900})
            page.on("console", lambda m: out.console_errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: out.page_errors.append(str(e)))
            page.on("requestfailed", lambda r: out.failed_requests.append(r.url[:120]))
            page.goto(url, wait_until="load")
            info = page.evaluate("""() => {
                const imgs = Array.from(document.images);
                return {n: imgs.length,
                        missing: imgs.filter(i => !i.complete || i.naturalWidth === 0)
                                     .map(i => i.alt || i.src.slice(0, 80)),
                        overflow: document.documentElement.scrollWidth - window.innerWidth};
            }""")
            out.images = info["n"]
            out.missing_images = info["missing"]
            out.overflow_px = max(0, int(info["overflow"]))
            if screenshot is not None:
                page.screenshot(path=str(screenshot), full_page=True)
        finally:
            browser.close()
    return out


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or len(args) > 2:
        print("usage: python -m marinesnow.report.browser REPORT.html [SCREENSHOT.png]", file=sys.stderr)
        return 2
    result = check_page(args[0], args[1] if len(args) > 1 else None)
    for p in result.problems:
        print(p)
    print(f"{result.images} images, {len(result.problems)} problems")
    return 1 if result.problems else 0


if __name__ == "__main__":
    sys.exit(main())
