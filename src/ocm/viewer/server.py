"""The viewer's local HTTP server: the page, its own assets, and the model behind the sliders.

Binds to 127.0.0.1 by default. It serves exactly: ``/`` (the page, with the data it was started
with: a pose, a replay of the log directory it was asked to show, or a live stream), ``/assets/<name>``
for the names of :data:`ocm.viewer.page.ASSETS`, and the JSON endpoints ``/api/fk``, ``/api/ik``,
``/api/workspace``, ``/api/ocm`` and (live) ``/stream``. Any other path, a ``..`` or an encoded one included, is a 404:
no file is looked up by a name taken from the request.

Query units at this edge: kPa, g, mm (labelled in the parameter names); SI inside.
"""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, urlsplit

import numpy as np

from ocm.errors import OcmError, RangeError
from ocm.viewer import page, scene


def _floats(query, name, n=None):
    raw = query.get(name, [""])[0]
    try:
        values = [float(v) for v in raw.split(",")] if raw else []
    except ValueError:
        raise RangeError(f"{name}={raw!r}: expected comma-separated numbers") from None
    if n is not None and len(values) != n:
        raise RangeError(f"{name}: expected {n} comma-separated numbers, got {len(values)}")
    return values


class Viewer:
    """The state a server answers from: the robot, the page data, a lock around the model."""

    def __init__(self, robot, data: dict, live=None, ocm=None):
        self.robot = robot
        self.data = data
        self.live = live
        self.ocm = ocm  # an OCMScene for the OCM view, or None
        self.lock = threading.Lock()  # one model query at a time (the model is not thread-safe)
        self._cloud = None

    def fk(self, query) -> dict:
        p = _floats(query, "p_kPa", 3 * self.robot.K)
        payload = _floats(query, "payload_g", 1)[0] / 1e3 if "payload_g" in query else None
        with self.lock:
            return scene.pose(self.robot, [v * 1e3 for v in p], payload)

    def ik(self, query) -> dict:
        x = [_floats(query, f"{a}_mm", 1)[0] / 1e3 for a in "xyz"]
        payload = _floats(query, "payload_g", 1)[0] / 1e3 if "payload_g" in query else None
        with self.lock:
            return scene.ik(self.robot, x, payload)

    def ocm_state(self, query) -> dict:
        if self.ocm is None:
            raise RangeError("this viewer shows no OCM: start it with `ocm view --ocm`")
        strain = _floats(query, "strain", 1)[0]
        p = _floats(query, "p_kPa", 1)[0] * 1e3
        bend = _floats(query, "bend_deg", 1)[0] * np.pi / 180 if "bend_deg" in query else 0.0
        with self.lock:
            return self.ocm.state(strain, p, bend)

    def workspace(self, query) -> dict:
        with self.lock:
            if self._cloud is None:
                self._cloud = scene.workspace_cloud(self.robot)
            return self._cloud


def handler(viewer: Viewer):
    """A request handler class bound to ``viewer``."""
    api = {"/api/fk": viewer.fk, "/api/ik": viewer.ik, "/api/workspace": viewer.workspace, "/api/ocm": viewer.ocm_state}

    class Handler(BaseHTTPRequestHandler):
        server_version = "ocm-view"

        def log_message(self, fmt, *args):  # quiet: the terminal shows the URL, not every request
            return

        def _send(self, code, body: bytes, ctype: str):
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def _json(self, code, obj):
            self._send(code, json.dumps(obj, allow_nan=False).encode(), "application/json")

        def do_GET(self):  # noqa: N802 (the http.server name)
            url = urlsplit(self.path)
            path = url.path
            if path == "/":
                return self._send(200, page.html(viewer.data, inline=False).encode(), "text/html; charset=utf-8")
            if path.startswith("/assets/") and path[len("/assets/"):] in page.ASSETS:
                name = path[len("/assets/"):]
                return self._send(200, page.asset(name), page.ASSETS[name] + "; charset=utf-8")
            if path in api:
                try:
                    return self._json(200, api[path](parse_qs(url.query)))
                except OcmError as exc:
                    return self._json(400, {"error": str(exc)})
            if path == "/stream" and viewer.live is not None:
                return viewer.live.serve(self)
            return self._send(404, b"not found\n", "text/plain")

    return Handler


def serve(viewer: Viewer, host: str = "127.0.0.1", port: int = 0) -> ThreadingHTTPServer:
    """A started server (its own thread) for ``viewer`` on host:port (0: any free port)."""
    httpd = ThreadingHTTPServer((host, port), handler(viewer))
    httpd.daemon_threads = True
    threading.Thread(target=httpd.serve_forever, name="ocm-view", daemon=True).start()
    return httpd


def url(httpd) -> str:
    host, port = httpd.server_address[:2]
    return f"http://{host}:{port}/"
