"""Open a dashboard page in headless Chromium (Debian's ``chromium``) and save a PNG.

``python -m dashboards.screenshot PAGE.html OUT.png [--width 1400]``: a
full-page screenshot, e.g. for ``docs/dashboard.png``. Uses the playwright
Python package with the system browser (no ``playwright install``, no
network).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

from PIL import Image

try:  # optional: the screenshot needs it, the rest of the dashboard does not
    from playwright.sync_api import sync_playwright
except ImportError:
    sync_playwright = None

#: Flags for a sandbox-less, network-quiet headless run (CI runs as root).
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def find_chromium() -> str | None:
    """The Chromium binary: ``$RPLAN_CHROMIUM``, then Debian's ``/usr/bin/chromium``, then ``PATH``."""
    for c in (os.environ.get("RPLAN_CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium"),
              shutil.which("chromium-browser"), shutil.which("google-chrome")):
        if c and Path(c).is_file() and os.access(c, os.X_OK):
            return c
    return None


def screenshot(page: Path, out: Path, width: int = 1400, height: int = 900, full_page: bool = True,
               wait_ms: int = 600, palette: bool = True) -> list[str]:
    """Save a screenshot of ``page``; returns the console errors seen."""
    if sync_playwright is None:
        raise RuntimeError("no playwright: pip install playwright (the system Chromium is used, no 'playwright install')")
    exe = find_chromium()
    if exe is None:
        raise RuntimeError("no Chromium found: apt-get install -y chromium (or set RPLAN_CHROMIUM)")
    errors: list[str] = []
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        try:
            pg = b.new_page(viewport={"width": width, "height": height})
            pg.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            pg.on("pageerror", lambda e: errors.append(str(e)))
            pg.goto(Path(page).resolve().as_uri())
            pg.wait_for_timeout(wait_ms)
            Path(out).parent.mkdir(parents=True, exist_ok=True)
            pg.screenshot(path=str(out), full_page=full_page)
        finally:
            b.close()
    if palette:  # 256-colour PNG: a third of the bytes, fine for charts on white
        with Image.open(out) as im:
            q = im.convert("RGB").quantize(colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
        q.save(out, optimize=True)
    return errors


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dashboards.screenshot")
    ap.add_argument("page")
    ap.add_argument("out")
    ap.add_argument("--width", type=int, default=1400)
    a = ap.parse_args(argv)
    errs = screenshot(Path(a.page), Path(a.out), a.width)
    for e in errs:
        print(f"console error: {e}", file=sys.stderr)
    print(a.out)
    return 1 if errs else 0


if __name__ == "__main__":
    sys.exit(main())
