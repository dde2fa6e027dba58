"""Live view of a running control loop, without slowing it.

The loop's side (:class:`Stream`, :class:`ViewedPlant`): the plant is wrapped, and each tick's
``read()`` and ``send_pressures()`` only store the latest values in a slot (a tuple assignment: no
I/O, no lock, no allocation beyond the tuple) in the loop's thread. A daemon thread wakes ``fps`` times
a second and sends the newest slot, if it changed, as one UDP datagram to 127.0.0.1 (non-blocking:
a full socket buffer or an absent viewer drops the frame and counts it). Frames between two sends
are skipped, never queued, so the loop's memory and time do not depend on the viewer.

The viewer's side (:class:`Hub`), in the `ocm view --live-port` process (started niced): a thread
receives the datagrams, draws the robot at the FK of the measured pressures (the commanded ones
where the plant reports none) while a browser watches, and pushes each frame to the browsers on
``/stream`` (server-sent events). The FK runs in that process, not in the loop's.
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import threading

from ocm.viewer import scene

FPS = 30.0  # frames sent per second (the issue asks >= 20)


class Stream:
    """The loop side: ``offer()`` in the loop's thread, sends from its own thread at ``fps``."""

    def __init__(self, port: int, fps: float = FPS, host: str = "127.0.0.1", sock=None, start: bool = True):
        self.address = (host, int(port))
        self.period = 1.0 / fps
        self.slot = None  # (count, t, p_cmd, p_meas): written by the loop, read by the sender
        self.offered = 0
        self.sent = 0
        self.dropped = 0
        self._last = 0
        self._sock = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ocm-view-stream", daemon=True)
        if start:  # (tests drive send_now() themselves)
            self._thread.start()

    def offer(self, t: float, p_cmd, p_meas) -> None:
        """Store the newest tick (the loop's thread; constant time, never blocks)."""
        self.offered += 1
        self.slot = (self.offered, t, p_cmd, p_meas)

    def send_now(self) -> bool:
        """Send the newest slot if it is new (the sender thread); False if nothing was sent."""
        slot = self.slot
        if slot is None or slot[0] == self._last:
            return False
        self._last = slot[0]
        n, t, p_cmd, p_meas = slot
        msg = {"n": n, "t": float(t), "p_cmd": [float(v) for v in p_cmd],
               "p_meas": None if p_meas is None else [float(v) for v in p_meas]}
        try:
            self._sock.sendto(json.dumps(msg).encode(), self.address)
            self.sent += 1
            return True
        except OSError:  # no buffer space, no viewer: drop this frame
            self.dropped += 1
            return False

    def _run(self):
        while not self._stop.is_set():
            self.send_now()
            self._stop.wait(self.period)

    def close(self):
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._sock.close()


class ViewedPlant:
    """A plant whose every tick is offered to a :class:`Stream`; everything else is the plant's."""

    def __init__(self, plant, stream: Stream):
        self._plant = plant
        self._stream = stream
        self._p_meas = None

    def read(self):
        m = self._plant.read()
        self._p_meas = m.pressure_Pa
        return m

    def send_pressures(self, p_Pa):
        applied = self._plant.send_pressures(p_Pa)
        self._stream.offer(self._plant.time(), applied, self._p_meas)
        return applied

    def __getattr__(self, name):
        return getattr(self._plant, name)


def viewed(make_plant, stream: Stream):
    """``make_plant(load)`` whose plants are :class:`ViewedPlant` on ``stream``."""
    return lambda *args, **kw: ViewedPlant(make_plant(*args, **kw), stream)


class Hub:
    """The viewer side: receives the loop's datagrams on 127.0.0.1:``port``, serves ``/stream``."""

    def __init__(self, robot, port: int = 0, host: str = "127.0.0.1"):
        self.robot = robot
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.settimeout(0.5)
        self.port = self.sock.getsockname()[1]
        self.frame = None  # the newest frame (JSON text)
        self.frames = 0
        self.clients = 0  # browsers on /stream
        self.cond = threading.Condition()
        self._stop = threading.Event()
        threading.Thread(target=self._receive, name="ocm-view-hub", daemon=True).start()

    def frame_of(self, msg: dict) -> dict:
        p = msg.get("p_meas")
        if p is None or not all(math.isfinite(v) for v in p):
            p = msg["p_cmd"]
        if len(p) != 3 * self.robot.K or not all(math.isfinite(v) for v in p):
            return None
        p = [min(max(v, self.robot.p_min), self.robot.p_max) for v in p]
        pose = scene.pose(self.robot, p)
        return {"t": msg["t"], "n": msg["n"], "pose": pose, "est": pose["tool"]}

    def _receive(self):
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                return
            if not self.clients and self.frame is not None:
                continue  # nobody watches: no FK (the first frame is kept for the page)
            try:
                frame = self.frame_of(json.loads(data))
            except (ValueError, KeyError, TypeError):
                continue  # not a frame of ours: ignored
            if frame is None:
                continue
            with self.cond:
                self.frame = json.dumps(frame, allow_nan=False)
                self.frames += 1
                self.cond.notify_all()

    def serve(self, handler) -> None:
        """Server-sent events to one browser until it goes away."""
        handler.send_response(200)
        handler.send_header("Content-Type", "text/event-stream")
        handler.send_header("Cache-Control", "no-store")
        handler.end_headers()
        seen = -1
        self.clients += 1
        try:
            while not self._stop.is_set():
                with self.cond:
                    self.cond.wait_for(lambda s=seen: self.frames != s or self._stop.is_set(), timeout=1.0)
                    frame, seen_now = self.frame, self.frames
                if frame is None or seen_now == seen:
                    handler.wfile.write(b": keep-alive\n\n")
                else:
                    handler.wfile.write(f"data: {frame}\n\n".encode())
                    seen = seen_now
                handler.wfile.flush()
        except (BrokenPipeError, ConnectionResetError):
            return
        finally:
            self.clients -= 1

    def close(self):
        self._stop.set()
        with self.cond:
            self.cond.notify_all()
        self.sock.close()


def start_viewer(robot_src: str, http_port: int = 8765):
    """Start `ocm view --live-port` in its own process (the FK and the drawing stay out of the loop's
    process); returns (process, Stream to it, URL). Stop with :func:`stop_viewer`."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    udp = probe.getsockname()[1]
    probe.close()
    cmd = [sys.executable, "-c", "from ocm.cli import main; main()", "view", "--robot", str(robot_src),
           "--live-port", str(udp), "--port", str(http_port)]
    # niced: on a busy machine the drawing yields the processor to the loop (and to an emulated rig)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, preexec_fn=lambda: os.nice(10))
    line = proc.stdout.readline()  # "ocm view: URL (Ctrl-C to stop)" once it serves
    if not line.startswith("ocm view: "):
        proc.wait(timeout=10)
        raise OSError(f"the live viewer did not start (exit code {proc.returncode})")
    return proc, Stream(udp), line.split()[2]


def stop_viewer(proc, stream: Stream) -> None:
    stream.close()
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
