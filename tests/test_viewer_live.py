"""The live stream: the loop's side never blocks or sends from the loop's thread, the run is the same
with and without a viewer (injected clock: no wall-clock verdict), the viewer draws the FK of the
streamed pressures."""

from __future__ import annotations

import json
import socket
import threading

import numpy as np
import pytest

from ocm.control.loop import run
from ocm.control.openloop import OpenLoopController
from ocm.control.reference import configuration_reference
from ocm.twin.plant import DigitalTwin
from ocm.viewer import live


class StuckSocket:
    """A socket whose sendto blocks until released, recording the calling threads."""

    def __init__(self):
        self.release = threading.Event()
        self.threads = set()
        self.sent = []

    def setblocking(self, flag):
        pass

    def sendto(self, data, address):
        self.threads.add(threading.get_ident())
        self.release.wait()
        self.sent.append(json.loads(data))
        return len(data)

    def close(self):
        self.release.set()


def _run(plant, ticks=120):
    t = np.arange(ticks) * 0.01
    rest = plant.model.equilibrium(np.zeros(3)).su
    su = rest + np.clip(t, 0, 1)[:, None] * np.array([0.01, 0.1, -0.05])
    ref = configuration_reference(plant.model, t, su, limits=plant.limits)
    clock = iter(np.arange(10 * ticks) * 1e-3)  # 1 ms per step of the controller: every tick in time
    return run(plant, OpenLoopController(plant.limits, 0.01), ref, clock=lambda: next(clock))


def test_a_stuck_viewer_neither_blocks_nor_changes_the_loop():
    plain = _run(DigitalTwin(seed=1))
    sock = StuckSocket()
    stream = live.Stream(9, sock=sock)  # the sender thread is stuck in sendto from the first tick on
    viewed = _run(live.ViewedPlant(DigitalTwin(seed=1), stream))
    assert plain.completed and viewed.completed and viewed.ticks == plain.ticks == 120
    assert viewed.deadline_misses == plain.deadline_misses == 0
    for k in ("p_cmd", "p_meas", "position_est"):
        np.testing.assert_array_equal(viewed.log[k], plain.log[k], err_msg=k)
    assert stream.offered == 120 and stream.slot[0] == 120  # every tick offered, only the newest kept
    assert threading.get_ident() not in sock.threads  # the loop's thread never sent
    sock.release.set()
    stream.close()
    assert len(sock.sent) <= 2  # frames skipped while stuck, never queued


def test_the_hub_draws_the_fk_of_the_streamed_pressures():
    from ocm.lut import default_lut
    from ocm.robot.model import Robot

    robot = Robot("paper_fit", lut=default_lut)
    hub = live.Hub(robot)
    stream = live.Stream(hub.port, start=False)
    try:
        stream.offer(1.25, [20e3, 0.0, 5e3], [19e3, 1e3, float("nan")])  # a NaN monitor: the commands are drawn
        assert stream.send_now()
        with hub.cond:
            assert hub.cond.wait_for(lambda: hub.frames >= 1, timeout=30)
            frame = json.loads(hub.frame)
        assert frame["t"] == 1.25 and frame["n"] == 1
        np.testing.assert_allclose(frame["est"], robot.fk(np.array([20e3, 0.0, 5e3]), saturate=True).position,
                                   atol=1e-6)
        assert not stream.send_now()  # nothing new: nothing sent
    finally:
        stream.close()
        hub.close()


def test_the_stream_drops_a_frame_when_nobody_listens():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now

    class Refused(StuckSocket):
        def sendto(self, data, address):
            raise ConnectionRefusedError(111, "refused")

    stream = live.Stream(port, sock=Refused(), start=False)
    stream.offer(0.0, [0.0] * 3, None)
    assert not stream.send_now() and stream.dropped == 1
    stream.close()
    with pytest.raises(AttributeError):
        live.ViewedPlant(object(), stream).no_such_attribute
