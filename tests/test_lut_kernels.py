"""The compiled LUT evaluators (ocm.lut_kernels) against the tables' independent numpy
evaluation (``HermiteTable.at``, the build path: einsum over the cell's power basis), their inside
tests against the table ranges, and the scalar, batch and robot entry points against each other."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from ocm import lut_kernels as lk
from ocm import threads
from ocm.design import PAPER
from ocm.lut import LUTGrid, build_lut

GRID = LUTGrid(n_strain=33, pressure_step_Pa=10e3, n_force=33, n_bend_strain=9, n_bend_angle=9,
               bend_pressure_step_Pa=20e3, n_bend_moment=9)


@pytest.fixture(scope="module", params=["relaxed", "prescribed"])
def lut(request):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the coarse grid trips the accuracy self-check
        return build_lut(PAPER, GRID, inner=request.param, progress=False)


def _inside(x, lo, hi):
    return (x >= lo) & (x <= hi)


def test_force_and_strain_equal_the_numpy_table_evaluation(lut):
    T, rng = lut._t, np.random.default_rng(1)
    (e0, e1), (p0, p1) = lut.strain_range, lut.pressure_range
    e = rng.uniform(e0 - 0.1, e1 + 0.1, 500)
    P = rng.uniform(p0 - 5e3, p1 + 5e3, 500)
    q = lut.force(e, P, clamp=True)
    ref = T["axial_force"].at(np.clip(e, e0, e1), np.clip(P, p0, p1))
    assert np.allclose(q.value, ref, rtol=1e-12, atol=1e-12)
    assert np.array_equal(q.inside, _inside(e, e0, e1) & _inside(P, p0, p1))
    # strain: normalised force between the edge tables, then the inverse table
    Pc = np.clip(P, p0, p1)
    fa, fb = T["strain_edge_lo"].at(Pc), T["strain_edge_hi"].at(Pc)
    F = rng.uniform(np.minimum(fa, fb) - 1.0, np.maximum(fa, fb) + 1.0)
    x = (F - fa) / (fb - fa)
    q = lut.strain(F, P, clamp=True)
    assert np.allclose(q.value, T["strain_inverse"].at(np.clip(x, 0, 1), Pc), rtol=1e-12, atol=1e-12)
    assert np.array_equal(q.inside, _inside(x, 0, 1) & _inside(P, p0, p1))


def test_pressure_equals_the_numpy_table_evaluation(lut):
    T, rng = lut._t, np.random.default_rng(2)
    e0, e1 = lut.pressure_strain_range
    p0, p1 = lut.pressure_range
    e = rng.uniform(e0, e1, 500)
    fa = T["pressure_edge_lo"].at(e)
    if lut._affine:  # F = F(e, p0) + (P - p0) dF/dP
        fb = fa + (p1 - p0) * T["pressure_slope"].at(e)
        F = rng.uniform(fa, fb)
        ref = p0 + (F - fa) / T["pressure_slope"].at(e)
    else:
        fb = T["pressure_edge_hi"].at(e)
        F = rng.uniform(fa, fb)
        ref = T["pressure_inverse"].at(e, (F - fa) / (fb - fa))
    q = lut.pressure(F, e)
    assert q.inside.all() and np.allclose(q.value, np.clip(ref, p0, p1), rtol=1e-12, atol=1e-9)
    out = lut.pressure(fb + 1.0, e, clamp=True)  # above the highest pressure's force
    assert not out.inside.any() and np.allclose(out.value, p1)


def test_bending_queries_equal_the_numpy_table_evaluation(lut):
    T, rng = lut._t, np.random.default_rng(3)
    be, bw, bp = lut._be, lut._bw, lut._bp
    eps0 = rng.uniform(be[0], be[2], 400)
    s = PAPER.l0_m * (1 + eps0)
    w = rng.uniform(0, bw[2], 400)
    P = np.where(np.arange(400) % 3 == 0, bp[0], rng.uniform(bp[0], bp[2], 400))  # on and off a node
    phi = w * s / PAPER.ring_radius
    ref = T["bend_moment"].at(eps0, w, P)
    q = lut.moment(phi, s, P)
    assert q.inside.all() and np.allclose(q.value, ref, rtol=1e-11, atol=1e-14)
    top = T["bend_edge_hi"].at(eps0, P)
    M = rng.uniform(0, 1, 400) * top
    q = lut.phi(M, s, P)
    ref = T["bend_inverse"].at(eps0, M / top, P) * s / PAPER.ring_radius
    assert q.inside.all() and np.allclose(q.value, ref, rtol=1e-11, atol=1e-13)
    # beyond the largest tabulated angle / moment, and beyond the length range
    assert not lut.moment(phi * 0 + 1.01 * bw[2] * s / PAPER.ring_radius, s, P, clamp=True).inside.any()
    q = lut.phi(1.01 * top, s, P, clamp=True)
    assert not q.inside.any() and np.allclose(q.value, bw[2] * s / PAPER.ring_radius, rtol=1e-9)
    s_long = PAPER.l0_m * (1 + be[2]) * 1.01
    assert not lut.moment(0.1, s_long, 0.0, clamp=True).inside


def test_scalar_batch_and_broadcast_paths_agree(lut):
    rng = np.random.default_rng(4)
    e = rng.uniform(*lut.strain_range, 20)
    P = np.linspace(*lut.pressure_range, 7)
    grid = lut.force(e[:, None], P[None, :])
    assert grid.value.shape == grid.inside.shape == (20, 7)
    for i in (0, 7, 19):
        for j in (0, 3, 6):
            q = lut.force(float(e[i]), float(P[j]))
            assert isinstance(q.value, float) and q.inside is True
            assert q.value == pytest.approx(grid.value[i, j], rel=1e-14, abs=1e-14)  # batches fuse multiply-adds
    F = grid.value
    eps = lut.strain(F, P[None, :]).value  # the coarse grid's round trip; the default grid's in test_lut
    assert eps.shape == (20, 7) and np.allclose(eps, e[:, None], atol=2e-2)
    assert np.allclose(eps[:, 4], lut.strain(F[:, 4], float(P[4])).value, rtol=1e-14, atol=1e-14)
    dF, dP = lut.dstrain(F, P[None, :]).value
    assert dF.shape == (20, 7)
    assert lut.dstrain(float(F[3, 2]), float(P[2])).value == pytest.approx((dF[3, 2], dP[3, 2]), rel=1e-12)


def test_robot_convention_and_clamped_derivatives(lut):
    """lk.strain (robot) zeroes both derivatives outside; lk.dstrain (the LUT's) keeps those of
    the clamped map: clamped in pressure, d eps/dF remains and d eps/dP vanishes."""
    B, LM = lk.pack_luts([lut.packed])
    p1 = lut.pressure_range[1]
    lo, hi = lut.force_range(p1)
    F = 0.5 * (float(lo) + float(hi))
    e, eF, eP, inside = lk.strain(LM, 0, B, F, p1 + 1e3)
    assert not inside and eF == eP == 0.0
    e2, dF, dP, inside2 = lk.dstrain(LM, 0, B, F, p1 + 1e3)
    assert not inside2 and e2 == e and dP == 0.0
    assert dF == pytest.approx(lut.dstrain(F, p1).value[0], rel=1e-12) and dF != 0.0


def test_non_finite_inputs_are_never_inside(lut):
    B, LM = lk.pack_luts([lut.packed])
    for fn, args in [(lk.force, (np.nan, 0.0)), (lk.force, (0.0, np.nan)), (lk.strain, (np.nan, 1e4)),
                     (lk.pressure, (np.nan, 0.1)), (lk.moment, (np.nan, 0.05, 0.0)), (lk.phi, (0.01, np.nan, 0.0))]:
        assert fn(LM, 0, B, *args)[-1] is False


def test_several_luts_share_one_blob(lut):
    small = lut
    other = build_lut(PAPER, GRID.model_copy(update={"n_strain": 17, "bending": False}), progress=False)
    B, LM = lk.pack_luts([small.packed, other.packed])
    assert LM.shape == (2, lk.L_SIZE) and LM[1, lk.L_HASB] == 0.0
    for li, t in enumerate((small, other)):
        assert lk.force(LM, li, B, 0.1, 15e3)[0] == pytest.approx(t.force(np.array([0.1]), 15e3).value[0], rel=1e-14)


def test_threaded_batches_equal_one_thread(lut, monkeypatch):
    rng = np.random.default_rng(5)
    e = rng.uniform(*lut.strain_range, 1001)
    P = rng.uniform(*lut.pressure_range, 1001)
    F = lut.force(e, P).value
    one = [lut.strain(F, P).value, *lut.dstrain(F, P).value, lut.moment(0.2, 0.05, P).value]
    monkeypatch.setattr(lk, "PARALLEL_MIN", 16)
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: {0, 1, 2})  # three parts on any machine
    assert threads.count(1001, 16) == 3
    many = [lut.strain(F, P).value, *lut.dstrain(F, P).value, lut.moment(0.2, 0.05, P).value]
    for a, b in zip(one, many):
        assert np.array_equal(a, b)
    F[500] = np.nan  # a bad point in the second part is still found
    with pytest.raises(Exception, match="finite"):
        lut.strain(F, P, clamp=True)
