"""Load an HTML file in headless Chromium (Debian package ``chromium``): screenshot + console lines.

Used by ``bench report --screenshot PNG`` and its test. The browser runs with a fresh profile and
without background networking, so a page that needs the network shows it as a console error or a
blank region rather than by fetching anything.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from bench.errors import BenchError

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--enable-logging=stderr", "--v=0")
_CONSOLE = re.compile(r":CONSOLE[:(]")


@dataclass(frozen=True)
class BrowserCheck:
    """``console``: every console message the page produced (the report has no script, so any
    message is an error); ``screenshot``: the PNG written."""

    screenshot: Path
    console: tuple[str, ...]


def find_chromium() -> str | None:
    return next((p for p in (shutil.which(n) for n in ("chromium", "chromium-browser")) if p), None)


def check_page(html_path: str | Path, png: str | Path, size: tuple[int, int] = (1400, 2000),
               timeout_s: float = 120.0) -> BrowserCheck:
    exe = find_chromium()
    if exe is None:
        raise BenchError("chromium not found (Debian: apt-get install -y chromium)")
    html_path, png = Path(html_path).resolve(), Path(png).resolve()
    if not html_path.is_file():
        raise FileNotFoundError(f"{html_path}: no such HTML file")
    png.parent.mkdir(parents=True, exist_ok=True)
    tmp_png = png.with_name(f".{png.name}.tmp.png")
    with tempfile.TemporaryDirectory(prefix="ngel-chromium-") as prof:
        cmd = [exe, *FLAGS, f"--user-data-dir={prof}", f"--window-size={size[0]},{size[1]}",
               f"--screenshot={tmp_png}", html_path.as_uri()]
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            tmp_png.unlink(missing_ok=True)
            raise BenchError(f"{html_path}: chromium did not finish within {timeout_s:.0f} s") from None
    if p.returncode != 0 or not tmp_png.is_file():
        tmp_png.unlink(missing_ok=True)
        tail = (p.stderr.strip().splitlines() or ["no output"])[-1]
        raise BenchError(f"{html_path}: chromium failed (exit {p.returncode}): {tail}")
    tmp_png.replace(png)
    return BrowserCheck(png, tuple(ln for ln in p.stderr.splitlines() if _CONSOLE.search(ln)))
