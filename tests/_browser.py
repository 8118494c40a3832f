"""Headless Chromium for the page tests: how far each scrolling table overflows its box."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest


def table_overflow(page: Path, tmp: Path, width: int = 1400) -> list[int]:
    """Per ``.scroll`` box of ``page`` at a ``width`` px window, its content's overflow [px].

    Skips the test when there is no Chromium.
    """
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("no chromium (Debian's chromium package)")
    probe = ("<script>document.body.setAttribute('data-overflow', Array.from("
             "document.querySelectorAll('.scroll')).map(d => d.scrollWidth - d.clientWidth)"
             ".join(','));</script></body>")
    copy = tmp / f"probe-{page.stem}.html"
    copy.write_text(page.read_text(encoding="utf-8").replace("</body>", probe),
                    encoding="utf-8")
    r = subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu",
                        "--no-first-run", "--disable-background-networking",
                        "--disable-component-update", "--disable-sync",
                        f"--user-data-dir={tmp / f'profile-{page.stem}'}",
                        f"--window-size={width},900", "--dump-dom", copy.as_uri()],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    text = r.stdout.split('data-overflow="', 1)[1].split('"', 1)[0]
    return [int(v) for v in text.split(",") if v]
