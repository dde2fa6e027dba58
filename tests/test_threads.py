"""ocm.threads: parts (one or several per thread) cover the batch once, in order; parts never nest; threaded solves equal
the serial ones."""

import numpy as np
import pytest

import ocm.actuator as actuator_mod
from ocm import threads
from ocm.actuator import Actuator
from ocm.design import PAPER


@pytest.fixture
def three_cpus(monkeypatch):
    """Three usable CPUs whatever the machine has, so the parts are really exercised."""
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: {0, 1, 2})


def test_parts_cover_the_batch_in_order_and_never_nest(three_cpus):
    assert threads.count(1000, 10) == 3 and threads.count(9, 10) == 1
    parts = threads.map_parts(lambda a, b: (a, b, threads.count(1000, 10)), 1000, 10)
    assert [p[:2] for p in parts] == [(0, 333), (333, 666), (666, 1000)]
    assert all(p[2] == 1 for p in parts)  # inside a part: serial
    assert threads.map_parts(lambda a, b: (a, b), 5, 10) == [(0, 5)]


def test_chunks_per_thread_cover_the_batch_in_order_on_at_most_that_many_threads(three_cpus):
    import threading

    # the first three parts meet at a barrier: they can pass it only if three threads run at once
    meet = threading.Barrier(3, timeout=30)
    first = {1000 * i // 12 for i in range(3)}

    def part(a, b):
        if a in first:
            meet.wait()
        return a, b, threading.get_ident()

    parts = threads.map_parts(part, 1000, 10, chunks=4)
    assert [p[:2] for p in parts] == [(1000 * i // 12, 1000 * (i + 1) // 12) for i in range(12)]
    ran_on = {p[2] for p in parts}
    assert len(ran_on) == 3 and threading.get_ident() not in ran_on  # three pool threads, not the caller
    assert threads.map_parts(lambda a, b: (a, b), 5, 1, parts=2, chunks=4) == [(i, i + 1) for i in range(5)]  # at most n


def test_serial_blocks_and_the_process_limit_run_batches_on_one_thread(three_cpus):
    with threads.serial():
        assert threads.count(1000, 10) == 1
        assert threads.map_parts(lambda a, b: (a, b), 1000, 10, parts=7) == [(0, 1000)]  # forced parts too
        with threads.serial():
            pass
        assert threads.count(1000, 10) == 1  # a nested block leaves the outer one serial
    assert threads.count(1000, 10) == 3
    threads.set_limit(2)
    try:
        assert threads.count(1000, 10) == 2
        assert len(threads.map_parts(lambda a, b: (a, b), 1000, 10, parts=7)) == 7  # tests force parts
    finally:
        threads.set_limit(threads.MAX_THREADS)
    assert threads.count(1000, 10) == 3


def test_threaded_axial_and_bending_batches_equal_serial(monkeypatch, three_cpus):
    act = Actuator(PAPER)
    eps = np.linspace(-0.5, 0.5, 64)[:, None]
    P = np.array([0.0, 1e4, 3e4])[None, :]
    phi = np.linspace(0.0, 1.0, 50)
    monkeypatch.setattr(actuator_mod, "PARALLEL_MIN", 10**9)
    one, m_one = act.axial(eps, P), act.moment(phi, 0.05, 2e4)
    monkeypatch.setattr(actuator_mod, "PARALLEL_MIN", 8)
    many, m_many = act.axial(eps, P), act.moment(phi, 0.05, 2e4)
    np.testing.assert_allclose(many.force, one.force, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(many.dforce_dl, one.dforce_dl, rtol=1e-8)
    np.testing.assert_allclose(m_many, m_one, rtol=1e-12, atol=1e-16)
