"""The viewer's one HTML page: served (assets by URL) or exported (everything inlined, no network).

The page is ``static/viewer.html`` with the scene data as JSON in a ``<script type="application/json">``
block, three.js (vendored, ``static/three.min.js``: three r187 and its OrbitControls bundled into one
file, see ``static/VENDOR.md``) and ``static/viewer.js``. An exported file has no URL in it at all: it
opens from disk with no server and no network.

An exported file holds the data and three.js gzip-compressed (base64 text in non-running script
blocks) and a loader (``static/unpack.js``) that unpacks them with the browser's
``DecompressionStream`` and then runs three.js and viewer.js as the served page does: a replay's
data (numbers as text) and three.js take about a third of their size, and three.js is in every
exported file.
"""

from __future__ import annotations

import base64
import functools
import gzip
import json
from importlib import resources
from pathlib import Path

from ocm.errors import RangeError

#: the files the server may send, by URL name (nothing else under static/ or anywhere is served)
ASSETS = {"three.min.js": "text/javascript", "viewer.js": "text/javascript", "viewer.css": "text/css"}


def _static(name: str) -> bytes:
    """The bytes of a file of ``static/`` (the page template, its loader and :data:`ASSETS`)."""
    return resources.files("ocm.viewer").joinpath("static", name).read_bytes()


def asset(name: str) -> bytes:
    """The bytes of one of :data:`ASSETS` (KeyError for any other name)."""
    if name not in ASSETS:
        raise KeyError(name)
    return _static(name)


def _json_in_html(data: dict) -> str:
    """JSON safe inside a <script> block (no '</' can close it; no NaN: JSON has none)."""
    return json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")


def _js_in_html(code: str) -> str:
    if "</script" in code.lower():
        raise RangeError("a script to inline contains '</script': it cannot be embedded in the page")
    return code


def _packed(text: str) -> str:
    """``text`` gzip-compressed (no time stamp: the same file for the same page), as base64."""
    return base64.b64encode(gzip.compress(text.encode("utf-8"), compresslevel=3, mtime=0)).decode("ascii")


@functools.cache
def _packed_asset(name: str) -> str:
    return _packed(asset(name).decode("utf-8"))


def html(data: dict, inline: bool) -> str:
    """The page for ``data`` (``scene``/``replay`` output with a ``mode``); ``inline``: self-contained
    (the data and three.js packed, :func:`_packed`, unpacked by ``static/unpack.js``)."""
    template = _static("viewer.html").decode("utf-8")
    if inline:
        style = f"<style>{asset('viewer.css').decode()}</style>"
        three = f'<script id="ocm-three" type="application/gzip">{_packed_asset("three.min.js")}</script>'
        viewer = (f'<script id="ocm-viewer" type="text/plain">{_js_in_html(asset("viewer.js").decode())}</script>\n'
                  f"<script>{_js_in_html(_static('unpack.js').decode())}</script>")
        kind, text = "application/gzip", _packed(_json_in_html(data))
    else:
        style = '<link rel="stylesheet" href="assets/viewer.css">'
        three = '<script src="assets/three.min.js"></script>'
        viewer = '<script src="assets/viewer.js"></script>'
        kind, text = "application/json", _json_in_html(data)
    title = data.get("title", "ocm view")
    return (template.replace("{{STYLE}}", style).replace("{{THREE}}", three).replace("{{VIEWER}}", viewer)
            .replace("{{TITLE}}", title.replace("<", "&lt;")).replace("{{DATA_TYPE}}", kind)
            .replace("{{DATA}}", text))


def export(path, data: dict) -> Path:
    """Write the self-contained page of ``data`` to ``path`` (.html); returns the path."""
    out = Path(path)
    if out.suffix.lower() not in (".html", ".htm"):
        raise RangeError(f"--export {out}: the file name must end in .html")
    if out.is_dir():
        raise RangeError(f"--export {out} is a directory: give a file name ending in .html")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(html(data, inline=True), encoding="utf-8")
    return out


CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                  "--enable-unsafe-swiftshader", "--disable-background-networking", "--disable-component-update",
                  "--disable-sync", "--no-first-run", "--disable-quic", "--hide-scrollbars")


def find_chromium() -> str | None:
    """The path of chromium (Debian's ``chromium`` or another distribution's ``chromium-browser``), or None."""
    import shutil

    return shutil.which("chromium") or shutil.which("chromium-browser")


def still(html_file, png_file, size=(960, 640), chromium: str | None = None, timeout_s: float = 120.0,
          fragment: str = "") -> Path:
    """A still image (PNG) of an exported page, taken by headless chromium from the file (no server);
    ``fragment``: the address's ``#...`` part (a replay opens at ``t=SECONDS``)."""
    import subprocess
    import tempfile

    exe = chromium or find_chromium()
    if exe is None:
        raise RangeError("--still needs chromium (Debian package chromium: `make browser` installs it)")
    png = Path(png_file).resolve()
    if png.suffix.lower() != ".png":
        raise RangeError(f"--still {png_file}: the file name must end in .png")
    png.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as profile:
        address = Path(html_file).resolve().as_uri() + (f"#{fragment}" if fragment else "")
        cmd = [exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}",
               "--virtual-time-budget=5000", f"--screenshot={png}", address]
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise RangeError(f"chromium took more than {timeout_s:g} s for the still of {html_file}") from None
    if done.returncode != 0 or not png.exists():
        raise RangeError(f"chromium could not take the still of {html_file} (exit code {done.returncode}): "
                         f"{done.stderr.strip()[-300:]}")
    return png
