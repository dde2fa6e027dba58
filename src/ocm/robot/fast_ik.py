"""Compiled (numba) IK kernels of the manipulator model (eq. 36), on the helpers of :mod:`ocm.robot.fast`.

* the closed-form configuration of a one-segment tool position and its tool-offset Newton
  (:func:`su_point`);
* per column the least pressure that gives its length under its floor forces, strains clipped at
  the stops (:func:`least_pressure`; the tests' numpy reference: ``tests/robot_oracle.py``), with
  the failure reasons as codes (:func:`pressures_point`);
* batches: :func:`pressures_batch` (configurations), :func:`ik_batch` (one-segment tool targets).

Packed constants as :mod:`ocm.robot.fast`.
"""

from __future__ import annotations

import math

import numpy as np

from ocm.compiling import njit
from ocm.lut_kernels import pressure, strain_f, strain_p
from ocm.robot import statics as st
from ocm.robot.fast import forces_at, in_parts, load_point, pose, rotate_to_base, solve_in_place
from ocm.robot.statics import SG_BSU, SG_EMAX, SG_EMIN, SG_F, SG_L0, SG_LMAT, SG_LUT, SG_SPACER, point_loads


@njit(cache=True, _nrt=False)
def su_point(target, p, SG, FR, base, has_tool, W, su, M, zc, zero):
    """Configuration su[p] (1, 3) of a one-segment robot whose tool point is at target[p] (3,) world
    (``Robot.su_for_position``): closed form, then Newton on the tool offset. Returns ok.
    W: statics.load_work(1, F); M (3, 4), zc (1, 3), zero (3,) scratch."""
    R = base
    x0, x1, x2 = target[p, 0] - R[0, 3], target[p, 1] - R[1, 3], target[p, 2] - R[2, 3]
    pb0 = x0 * R[0, 0] + x1 * R[1, 0] + x2 * R[2, 0]
    pb1 = x0 * R[0, 1] + x1 * R[1, 1] + x2 * R[2, 1]
    pb2 = x0 * R[0, 2] + x1 * R[1, 2] + x2 * R[2, 2]
    r = math.hypot(pb0, pb1)
    theta = 2.0 * math.atan2(r, pb2)
    phi = math.atan2(pb1, pb0)
    half = theta / 2
    sinc = 1.0 - half * half / 6.0 if half < 1e-8 else math.sin(half) / half
    S = math.sqrt(pb0 * pb0 + pb1 * pb1 + pb2 * pb2) / max(sinc, 1e-300)
    ok = (pb2 > 0) or (r > 0 and theta < math.pi)
    ok = ok and theta < math.pi
    su[p, 0, 0], su[p, 0, 1], su[p, 0, 2] = S, theta * math.cos(phi), theta * math.sin(phi)
    if has_tool:
        e0 = e1 = e2 = math.inf
        for _ in range(30):
            # evaluated at the lengths clipped at 1e-6 m (a Newton step may pass through a zero length)
            for c in range(3):
                v = 0.0
                for i in range(3):
                    b = SG_LMAT + 3 * i
                    li = max(su[p, 0, 0] * SG[0, b] + su[p, 0, 1] * SG[0, b + 1] + su[p, 0, 2] * SG[0, b + 2], 1e-6)
                    v += li * SG[0, SG_BSU + 3 * c + i]
                zc[0, c] = v
            point_loads(zc, 0.0, zero, zero, SG, FR, True, True, W, W[6], W[7], W[10])
            pt, dpt = W[4], W[5]
            e0, e1, e2 = pb0 - pt[0], pb1 - pt[1], pb2 - pt[2]
            if max(abs(e0), abs(e1), abs(e2)) < 1e-13:
                break
            for i in range(3):
                for c in range(3):
                    M[i, c] = dpt[i, c]
            M[0, 3], M[1, 3], M[2, 3] = e0, e1, e2
            if not solve_in_place(M, 3):
                break
            for c in range(3):
                su[p, 0, c] += M[c, 3]
        ok = ok and max(abs(e0), abs(e1), abs(e2)) < 1e-9
    lmin = math.inf
    for i in range(3):
        b = SG_LMAT + 3 * i
        lmin = min(lmin, su[p, 0, 0] * SG[0, b] + su[p, 0, 1] * SG[0, b + 1] + su[p, 0, 2] * SG[0, b + 2])
    return ok and lmin > 0


@njit(cache=True)
def su_batch(target, SG, FR, base, has_tool):
    """:func:`su_point` over targets (N, 3): (su (N, 1, 3), ok (N,))."""
    N = target.shape[0]
    su = np.zeros((N, 1, 3))
    ok = np.zeros(N, dtype=np.bool_)
    W = st.load_work(1, int(SG[0, SG_F]))
    M, zc, zero = np.zeros((3, 4)), np.zeros((1, 3)), np.zeros(3)
    for p in range(N):
        ok[p] = su_point(target, p, SG, FR, base, has_tool, W, su, M, zc, zero)
    return su, ok


@njit(cache=True, _nrt=False)
def column_residual(LM, li, B, forces, k, i, F, l0, sp, emin, emax, P, strains):
    """(r, dr/dP, all floors at a stop) of one column at pressure P: ``r = sum_j l0 (1 + eps_j) + F sp``
    minus nothing (the caller subtracts its target), with every strain clipped at the limits (the stops
    of the FK); strains[k, j, i] receive the clipped strains."""
    pj, pt, pfa, psp, pdfa, pdfb, pok = strain_p(LM, li, B, P)
    lsum = 0.0
    ePs = 0.0
    stop = True
    for j in range(F):
        e, _eF, eP, _inside = strain_f(LM, li, B, forces[k, j, i], pj, pt, pfa, psp, pdfa, pdfb, pok)
        if e >= emax:
            e, eP = emax, 0.0
        elif e <= emin:
            e, eP = emin, 0.0
        else:
            stop = False
        strains[k, j, i] = e
        lsum += l0 * (1.0 + e) + sp
        ePs += eP
    return lsum, l0 * ePs, stop


@njit(cache=True, _nrt=False)
def least_pressure(LM, li, B, forces, k, i, F, l0, sp, emin, emax, target, P0, pmin, pmax, tol, reach, max_iter,
                   strains):
    """The least pressure in [pmin, pmax] at which column i of segment k reaches length ``target``
    (m) under its floor forces, strains clipped at the stops: the column length is continuous and
    nondecreasing in P, flat where every floor is at a stop, so the solutions form an interval and
    its lower end is returned (safeguarded Newton from P0 inside a bracket, bisection where the
    length is flat). A target beyond the column's range by at most ``reach`` (m) is clamped to it.

    Returns (P, code, gap, residual): code 0 reached (``gap`` = how far the target was clamped,
    m), 1 too long even at pmin, 2 too short even at pmax, 3 (-3) beyond a stop (too long / too
    short with every floor at its stop), 4 not converged; ``residual`` the last length error (m)."""
    lo, dlo, stop_lo = column_residual(LM, li, B, forces, k, i, F, l0, sp, emin, emax, pmin, strains)
    r = lo - target
    if r >= -tol:  # long enough at the least pressure
        if r <= tol:
            return pmin, 0, 0.0, r
        if r <= reach:
            return pmin, 0, r, r
        return pmin, (-3 if stop_lo else 1), r, r
    hi, dhi, stop_hi = column_residual(LM, li, B, forces, k, i, F, l0, sp, emin, emax, pmax, strains)
    shift = 0.0
    if hi - target < -tol:
        gap = target - hi
        if gap > reach:
            return pmax, (3 if stop_hi else 2), gap, hi - target
        shift = gap  # within reach: the least pressure of the column's longest length
    goal = target - shift
    a, b = pmin, pmax  # g(a) < -tol <= g(b), g = length - goal
    ra, dra = lo - goal, dlo
    P = min(max(P0, pmin), pmax)
    for _it in range(max_iter):
        length, dr, _stop = column_residual(LM, li, B, forces, k, i, F, l0, sp, emin, emax, P, strains)
        r = length - goal
        if r < -tol:
            a, ra, dra = P, r, dr
        else:
            b = P
            if r <= tol and dr > 0.0:
                return P, 0, shift, r
        if b - a <= 1e-7:
            if b != P:
                r = column_residual(LM, li, B, forces, k, i, F, l0, sp, emin, emax, b, strains)[0] - goal
            return b, 0, shift, r
        # Newton from P where the length has a slope, else from the lower end, else bisection
        nxt = P - r / dr if dr > 0.0 else math.nan
        if not (a < nxt < b):
            nxt = a - ra / dra if dra > 0.0 else math.nan
            if not (a < nxt < b) or nxt == P:
                nxt = 0.5 * (a + b)
        P = nxt
    return P, 4, shift, r


@njit(cache=True, _nrt=False)
def pressures_point(z, mt, fe, me, SG, FR, B, LM, pmin, pmax, tol, reach, max_iter, W, out, dout, fb, forces,
                    strains, Pout, info, p):
    """Pressures Pout[p] (3K,) that hold configuration z (K, 3) (``Robot.pressures_for``): the column
    forces from the statics, then per column the least pressure that gives its length
    (:func:`least_pressure`, started from the LUT's pressure of the mean strain).

    forces, strains[p] (K, Fmax, 3) receive the statics and the strains; info[p] (5,) the first
    failure: code (0 ok, 1 below pressure_min, 2 above pressure_max, 3 a strain beyond a stop, 4 not
    converged), segment, column, floor. Returns (value, gap): the mean strain the column would need
    (code 3) or the residual (code 4), and the largest clamp of a target length within ``reach`` (m).
    """
    forces_at(z, mt, fe, me, SG, FR, B, LM, W, out, dout, fb, forces[p])
    for q in range(5):
        info[p, q] = 0
    value = 0.0
    gap_max = 0.0
    for k in range(z.shape[0]):
        li = int(SG[k, SG_LUT])
        F = int(SG[k, SG_F])
        l0, sp = SG[k, SG_L0], SG[k, SG_SPACER]
        emin, emax = SG[k, SG_EMIN], SG[k, SG_EMAX]
        for i in range(3):
            b = SG_LMAT + 3 * i
            target = z[k, 0] * SG[k, b] + z[k, 1] * SG[k, b + 1] + z[k, 2] * SG[k, b + 2]
            fsum = 0.0
            for j in range(F):
                fsum += forces[p, k, j, i]
            e_mean = (target / F - sp) / l0 - 1.0
            P0 = pressure(LM, li, B, fsum / F, e_mean)[0]
            P, code, gap, r = least_pressure(LM, li, B, forces[p], k, i, F, l0, sp, emin, emax, target, P0, pmin,
                                             pmax, tol, reach, max_iter, strains[p])
            Pout[p, 3 * k + i] = P
            if code == 0:
                gap_max = max(gap_max, gap)
            elif info[p, 0] == 0:
                info[p, 0], info[p, 1], info[p, 2] = abs(code), k, i
                value = e_mean if abs(code) == 3 else r
    return value, gap_max


@njit(cache=True)
def pressures_batch(z, mt, fe, me, SG, FR, B, LM, pmin, pmax, tol, reach, max_iter):
    """:func:`pressures_point` over configurations z (N, K, 3); mt, fe, me as :func:`fk_batch`.
    Returns P (N, 3K), [forces, strains] (2, N, K, Fmax, 3), info (N, 5), value (N,), gap (N,), failures."""
    N, K = z.shape[0], z.shape[1]
    Fmax = st.max_floors(SG)
    P = np.zeros((N, 3 * K))
    FS = np.zeros((2, N, K, Fmax, 3))
    forces, strains = FS[0], FS[1]  # (C-contiguous, the layout of ik_batch's: one compilation of pressures_point)
    info = np.zeros((N, 5), dtype=np.int64)
    value = np.zeros(N)
    gap = np.zeros(N)
    W = st.load_work(K, Fmax)
    out, dout, fb = W[6], W[7], W[10]
    feb = np.zeros(3)
    meb = np.zeros(3)
    zp = np.empty((K, 3))
    bad = 0
    for p in range(N):
        load_point(z, fe, me, p, FR, zp, feb, meb)
        value[p], gap[p] = pressures_point(zp, mt[p if mt.shape[0] > 1 else 0], feb, meb, SG, FR, B, LM, pmin, pmax,
                                           tol, reach, max_iter, W, out, dout, fb, forces, strains, P, info, p)
        bad += info[p, 0] != 0
    return P, FS, info, value, gap, bad


@njit(cache=True)
def ik_outputs(N, F):
    """Output arrays of :func:`ik_points` for N targets of a one-segment robot with F floors (one allocation):
    su, lengths (N, 1, 3), P (N, 3), pos (N, 3), quat (N, 4), value, gap (N,), forces, strains (N, 1, F, 3),
    T (N, 4, 4), info (N, 5)."""
    buf = np.zeros(N * (18 + 6 * F + 16))
    su = buf[:3 * N].reshape((N, 1, 3))
    lengths = buf[3 * N:6 * N].reshape((N, 1, 3))
    P = buf[6 * N:9 * N].reshape((N, 3))
    pos = buf[9 * N:12 * N].reshape((N, 3))
    quat = buf[12 * N:16 * N].reshape((N, 4))
    value = buf[16 * N:17 * N]
    gap = buf[17 * N:18 * N]
    o = 18 * N
    forces = buf[o:o + 3 * F * N].reshape((N, 1, F, 3))
    strains = buf[o + 3 * F * N:o + 6 * F * N].reshape((N, 1, F, 3))
    o += 6 * F * N
    T = buf[o:o + 16 * N].reshape((N, 4, 4))
    return su, lengths, P, pos, quat, value, gap, forces, strains, T, np.zeros((N, 5), dtype=np.int64)


@njit(cache=True)
def ik_points(target, mt, fe, me, rest, SG, FR, B, LM, base, has_tool, pmin, pmax, tol, reach, max_iter,
              su, lengths, P, pos, quat, value, gap, forces, strains, T, info):
    """IK of every target (N, 3) into the arrays of :func:`ik_outputs` (own scratch: one thread per
    call). Returns the number of unreachable targets."""
    F = int(SG[0, SG_F])
    buf = np.zeros(59)
    Ms = buf[0:12].reshape((3, 4))
    zc = buf[12:15].reshape((1, 3))
    zero = buf[15:18]
    A = buf[18:34].reshape((4, 4))
    Tw = buf[34:50].reshape((4, 4))
    feb, meb = buf[50:53], buf[53:56]
    zp = buf[56:59].reshape((1, 3))
    W = st.load_work(1, F)
    lw, dlw, fb = W[6], W[7], W[10]
    bad = 0
    for p in range(target.shape[0]):
        ok = su_point(target, p, SG, FR, base, has_tool, W, su, Ms, zc, zero)
        if not ok:
            for c in range(3):
                su[p, 0, c] = rest[0, c]
        for c in range(3):
            zp[0, c] = su[p, 0, c]
        rotate_to_base(fe, me, p, FR, feb, meb)
        value[p], gap[p] = pressures_point(zp, mt[p if mt.shape[0] > 1 else 0], feb, meb, SG, FR, B, LM, pmin, pmax,
                                           tol, reach, max_iter, W, lw, dlw, fb, forces, strains, P, info, p)
        info[p, 4] = 0 if ok else 1
        bad += info[p, 0] != 0 or not ok
        # lengths, and the pose of the configuration (lengths clipped at 1e-9 m)
        for i in range(3):
            b = SG_LMAT + 3 * i
            lengths[p, 0, i] = su[p, 0, 0] * SG[0, b] + su[p, 0, 1] * SG[0, b + 1] + su[p, 0, 2] * SG[0, b + 2]
        for c in range(3):
            v = 0.0
            for i in range(3):
                v += max(lengths[p, 0, i], 1e-9) * SG[0, SG_BSU + 3 * c + i]
            zp[0, c] = v
        pose(zp, SG, base, FR, T, quat, p, A, Tw)
        for c in range(3):
            pos[p, c] = T[p, c, 3]
    return bad


@njit(cache=True, nogil=True)
def ik_batch(target, mt, fe, me, rest, SG, FR, B, LM, base, has_tool, pmin, pmax, tol, reach, max_iter):
    """IK of tool targets (N, 3) for a one-segment robot (``Robot.ik``): configuration (su_point,
    the rest configuration where no arc reaches the target), pressures (pressures_point), pose.

    ``mt`` (1 or N) tool mass (kg); ``fe``, ``me`` ((1 or N), 3) world external force and moment.
    Returns su, lengths (N, 1, 3), P (N, 3), forces, strains (N, F, 3), tool position (N, 3),
    quaternion (N, 4), info (N, 5) as pressures_batch with info[:, 4] = 1 where no arc reaches the
    target, value and gap (N,) as pressures_batch, and the number of unreachable targets."""
    N = target.shape[0]
    su, lengths, P, pos, quat, value, gap, forces, strains, T, info = ik_outputs(N, int(SG[0, SG_F]))
    bad = ik_points(target, mt, fe, me, rest, SG, FR, B, LM, base, has_tool, pmin, pmax, tol, reach, max_iter,
                    su, lengths, P, pos, quat, value, gap, forces, strains, T, info)
    return su, lengths, P, forces[:, 0], strains[:, 0], pos, quat, info, value, gap, bad


def ik_run(*args, parts=None):
    """:func:`ik_batch` (same arguments and results) on :func:`ocm.robot.fast.in_parts`: the parts'
    arrays joined, their unreachable counts summed."""
    out = in_parts(ik_batch, args, (0, 1, 2, 3), parts)
    if len(out) == 1:
        return out[0]
    return tuple(np.concatenate(z) for z in zip(*(o[:10] for o in out))) + (sum(o[10] for o in out),)
