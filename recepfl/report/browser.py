"""Render a report's ``index.html`` in headless Chromium and report what a reader would see wrong:
elements wider than the page and images that do not load (the report's layout check).

The page is copied beside the original with a small script appended that, once everything has
loaded, measures every element against the viewport and every image's natural size, and writes
its findings into an attribute of ``<body>``; Chromium's ``--dump-dom`` prints the DOM after that.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
from pathlib import Path

#: Debian's package name; `.ci/run` installs it when missing
CHROMIUM = "chromium"

_PROBE = """<script>
window.addEventListener('load', function () {
  var width = document.documentElement.clientWidth, wide = [];
  document.querySelectorAll('body *').forEach(function (el) {
    var r = el.getBoundingClientRect();
    if (r.width > 0 && (r.right > width + 1 || r.left < -1)) {
      wide.push(el.tagName.toLowerCase() + (el.id ? '#' + el.id : '') +
                (el.className ? '.' + String(el.className).split(' ')[0] : '') + ' right=' + Math.round(r.right));
    }
  });
  var broken = [];
  Array.prototype.forEach.call(document.images, function (img) {
    if (!(img.complete && img.naturalWidth > 0)) { broken.push(img.getAttribute('src')); }
  });
  document.body.setAttribute('data-layout', JSON.stringify({
    viewport: width, page: document.documentElement.scrollWidth, wide: wide, broken: broken,
    images: document.images.length}));
});
</script>"""


def chromium_flags(profile: Path, width: int, height: int) -> list[str]:
    return ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--no-first-run", "--disable-sync", f"--user-data-dir={profile}",
            f"--window-size={width},{height}", "--hide-scrollbars", "--virtual-time-budget=10000"]


def check_layout(index: str | Path, width: int = 1280, height: int = 900, timeout: float = 120.0) -> dict:
    """Load ``index`` at ``width`` px in headless Chromium: {viewport, page, wide, broken, images}.

    ``wide``: elements reaching beyond the viewport (tag#id.class right=px); ``broken``: image
    sources that did not load; ``page``: the document's scroll width (> viewport: a horizontal
    scroll bar). Raises FileNotFoundError when Chromium is not installed.
    """
    exe = shutil.which(CHROMIUM)
    if exe is None:
        raise FileNotFoundError(f"{CHROMIUM} is not installed (Debian: apt-get install -y chromium)")
    index = Path(index).resolve()
    probe = index.with_name(".layout_check.html")
    probe.write_text(index.read_text().replace("</body>", _PROBE + "</body>"))
    try:
        with tempfile.TemporaryDirectory() as profile:
            out = subprocess.run([exe, *chromium_flags(Path(profile), width, height), "--dump-dom", probe.as_uri()],
                                 capture_output=True, text=True, timeout=timeout)
    finally:
        probe.unlink(missing_ok=True)
    import re

    found = re.search(r"data-layout=\"([^\"]*)\"", out.stdout)
    if not found:
        raise RuntimeError(f"chromium rendered no layout report (exit {out.returncode}): {out.stderr.strip()[-300:]}")
    import html

    return json.loads(html.unescape(found.group(1)))


def screenshot(index: str | Path, png: str | Path, width: int = 1280, height: int = 6000, timeout: float = 120.0) -> Path:
    """A PNG of the rendered page (for a person to look at)."""
    exe = shutil.which(CHROMIUM)
    if exe is None:
        raise FileNotFoundError(f"{CHROMIUM} is not installed (Debian: apt-get install -y chromium)")
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([exe, *chromium_flags(Path(profile), width, height), f"--screenshot={Path(png).resolve()}",
                        Path(index).resolve().as_uri()], capture_output=True, timeout=timeout, check=False)
    return Path(png)
