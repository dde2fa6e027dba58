"""Compiled (numba) fast path of the manipulator model: FK (eq. 35), IK (eq. 36), hold check.

Used by :class:`ocm.robot.model.Robot` when every segment's LUT is an :class:`ocm.lut.ActuatorLUT`
with bending tables (the project's LUTs); other OCM maps (any object with the LUT's methods) take
the numpy path of the model. The algorithms are those of the numpy path, point by point:

* the LUT queries the model needs (``strain`` with its exact derivatives, ``force``, ``moment``,
  ``pressure``, all with ``clamp=True``) are the compiled evaluators of :mod:`ocm.lut_kernels`,
  the same ones behind the LUT's own methods;
* the load geometry is :func:`ocm.robot.statics.point_loads` (one source for both paths) with
  its exact derivatives, so the Newton Jacobian of the FK is analytic (the backbone force
  linearised in S with its exact stiffness and the OCM bending stiffness frozen per step, as in
  the numpy path);
* Newton's method per point, started (without ``z0``) by one fixed-point step from the rest
  configuration; each point stops when its own last step moves no column by more than ``tol``;
  batches of at least PARALLEL_MIN points run on numba's threads (identical results);
* the closed-form configuration of a tool position and its tool-offset Newton; the per-column
  scalar pressure solve of the IK, with its failure reasons as codes.

Kernels take packed constants: ``SG``/``FR`` of :mod:`ocm.robot.statics`, the LUT blob ``B`` and
the LUT rows ``LM`` of :mod:`ocm.lut_kernels`. Batch arguments with a leading dimension 1 broadcast over the batch.
"""

from __future__ import annotations

import math
import threading

import numba
import numpy as np
from numba import njit, prange

from ocm import lut_kernels as lk
from ocm.lut_kernels import force, moment, pressure, strain, strain_f, strain_p
from ocm.robot import statics as st
from ocm.robot.statics import (SG_BACKBONE, SG_BSU, SG_COS, SG_EMAX, SG_EMIN, SG_F, SG_K2, SG_L0, SG_LMAT,
                               SG_LUT, SG_SIN, SG_SPACER, FR_RB, FR_TOOL, load_work, point_loads, share_terms)

PSI_MIN = 1e-4  # rad: M_B / psi is evaluated at max(psi, PSI_MIN) (M_B is linear near 0)
STEP_MAX = (0.02, 0.2, 0.2)  # FK Newton step limits per segment coordinate (S, ux, uy): m, rad, rad

#: batches at least this large run on numba's threads (from the main thread only, see threads())
PARALLEL_MIN = 512


def threads() -> int:
    """Threads for the parallel FK: numba's thread count in the main thread, else 1 (a parallel kernel
    is launched from one Python thread at a time)."""
    return numba.get_num_threads() if threading.current_thread() is threading.main_thread() else 1


# ----------------------------------------------------------------------------- LUT evaluation
def usable(lut) -> bool:
    """Whether ``lut`` can be evaluated by the compiled kernels (an ActuatorLUT with bending tables)."""
    packed = getattr(lut, "packed", None)
    return packed is not None and packed[1][lk.L_HASB] != 0.0


def pack_luts(luts):
    """(B, LM): the coefficient blob and one row of grid parameters per LUT (:mod:`ocm.lut_kernels`)."""
    return lk.pack_luts([lut.packed for lut in luts])


# ----------------------------------------------------------------------------- statics at a point
@njit(cache=True)
def passive(z, k, SG, LM, B):
    """(F_bb, dF_bb/dS, kb) of segment k at z (``Robot.passive``)."""
    li = int(SG[k, SG_LUT])
    S, ux, uy = z[k, 0], z[k, 1], z[k, 2]
    F = SG[k, SG_F]
    l0, sp = SG[k, SG_L0], SG[k, SG_SPACER]
    s_bb = S / F - sp
    fbb = dfbb = 0.0
    bb = SG[k, SG_BACKBONE] != 0.0
    if bb:
        fbb = force(LM, li, B, s_bb / l0 - 1.0, 0.0)[0]
        eF = strain(LM, li, B, fbb, 0.0)[1]
        dfbb = (1.0 / eF if eF != 0.0 else 0.0) / (F * l0)
    psi = max(math.hypot(ux, uy) / F, PSI_MIN)
    kb = 0.0
    for i in range(3):
        b = SG_LMAT + 3 * i
        li_ = S * SG[k, b] + ux * SG[k, b + 1] + uy * SG[k, b + 2]
        kb += moment(LM, li, B, psi, li_ / F - sp, 0.0)[0] / psi
    if bb:
        kb += moment(LM, li, B, psi, s_bb, 0.0)[0] / psi
    return fbb, dfbb, kb


@njit(cache=True)
def work(K, Fmax):
    """Work arrays of the point kernels (views of one allocation besides statics.load_work): the load
    work tuple and, for :func:`evaluate`, G (K, 3), [dG/dz, dG/dP] (2, 3K, 3K), [forces, strains]
    (2, K, Fmax, 3), dl/dz (3, 3K), the pressure parts of the columns (3K, 7), the Newton system
    (3K, 3K + 1), for :func:`pose` two 4 x 4, and the current z (K, 3), f_ext, m_ext (3,)."""
    n = 3 * K
    sizes = (K * 3, 2 * n * n, 2 * K * Fmax * 3, 3 * n, n * 7, n * (n + 1), 16, 16, K * 3, 3, 3)
    total = 0
    for v in sizes:
        total += v
    buf = np.zeros(total)
    o = 0
    G = buf[o:o + sizes[0]].reshape((K, 3))
    o += sizes[0]
    J2 = buf[o:o + sizes[1]].reshape((2, n, n))
    o += sizes[1]
    FS = buf[o:o + sizes[2]].reshape((2, K, Fmax, 3))
    o += sizes[2]
    dl = buf[o:o + sizes[3]].reshape((3, n))
    o += sizes[3]
    PP = buf[o:o + sizes[4]].reshape((n, 7))
    o += sizes[4]
    M = buf[o:o + sizes[5]].reshape((n, n + 1))
    o += sizes[5]
    A = buf[o:o + 16].reshape((4, 4))
    o += 16
    Tw = buf[o:o + 16].reshape((4, 4))
    o += 16
    zp = buf[o:o + K * 3].reshape((K, 3))
    o += K * 3
    feb = buf[o:o + 3]
    meb = buf[o + 3:o + 6]
    return st.load_work(K, Fmax), G, J2, FS, dl, PP, M, A, Tw, zp, feb, meb


@njit(cache=True)
def prepare(P, p, SG, LM, B, PP):
    """Pressure parts (:func:`strain_p`) of every column of point p of P (N, 3K) into PP (3K, 7)."""
    for k in range(SG.shape[0]):
        li = int(SG[k, SG_LUT])
        for i in range(3):
            c = 3 * k + i
            j, t, fa, span, dfa, dfb, okP = strain_p(LM, li, B, P[p, c])
            PP[c, 0], PP[c, 1], PP[c, 2], PP[c, 3] = j, t, fa, span
            PP[c, 4], PP[c, 5], PP[c, 6] = dfa, dfb, 1.0 if okP else 0.0


@njit(cache=True)
def forces_at(z, mt, fe, me, SG, FR, B, LM, W, out, dout, fb, forces):
    """Column forces (K, Fmax, 3) at configuration z (``Robot.column_forces``, full passive terms)."""
    point_loads(z, mt, fe, me, SG, FR, False, False, W, out, dout, fb)
    for k in range(z.shape[0]):
        F = int(SG[k, SG_F])
        fbb, _, kb = passive(z, k, SG, LM, B)
        mxp = kb * z[k, 2] / F
        myp = kb * z[k, 1] / F
        for j in range(F):
            for i in range(3):
                forces[k, j, i] = share_terms(out[k, j, 0] - fbb, out[k, j, 1] + mxp, out[k, j, 2] - myp,
                                              SG[k, SG_K2], SG[k, SG_COS + i], SG[k, SG_SIN + i])


@njit(cache=True)
def evaluate(z, SG, B, LM, jac, out, dout, PP, G, J2, FS, dl):
    """The FK map at z from its floor loads ``out`` (and with ``jac`` their derivatives ``dout``,
    statics.point_loads) and the pressures prepared in PP (:func:`prepare`): loads -> forces ->
    strains (clipped at the limits) -> lengths -> G(z) (eq. 35).

    Fills G (K, 3), with ``jac`` J2[0] = dG/dz, the Newton Jacobian (backbone force linear in S with
    its exact stiffness, OCM bending stiffness frozen), and J2[1] = dG/dP; FS[0] the forces, FS[1]
    the strains (K, Fmax, 3); dl (3, 3K) scratch. Returns whether some OCM is at a strain limit or
    outside the LUT. (Few array arguments: each costs two reference-count calls per call.)
    """
    K = z.shape[0]
    n = 3 * K
    sat = False
    for k in range(K):
        li = int(SG[k, SG_LUT])
        F = int(SG[k, SG_F])
        l0, sp = SG[k, SG_L0], SG[k, SG_SPACER]
        emin, emax, k2 = SG[k, SG_EMIN], SG[k, SG_EMAX], SG[k, SG_K2]
        fbb, dfbb, kb = passive(z, k, SG, LM, B)
        mxp = kb * z[k, 2] / F
        myp = kb * z[k, 1] / F
        kbF = kb / F
        lk0 = lk1 = lk2 = 0.0
        for i in range(3):
            c, s = SG[k, SG_COS + i], SG[k, SG_SIN + i]
            col = 3 * k + i
            pj, pt, pfa, psp, pdfa, pdfb, pok = (int(PP[col, 0]), PP[col, 1], PP[col, 2], PP[col, 3], PP[col, 4],
                                                 PP[col, 5], PP[col, 6] != 0.0)
            lsum = 0.0
            ePs = 0.0
            if jac:
                for q in range(n):
                    dl[i, q] = 0.0
            for j in range(F):
                f = share_terms(out[k, j, 0] - fbb, out[k, j, 1] + mxp, out[k, j, 2] - myp, k2, c, s)
                e, eF, eP, inside = strain_f(LM, li, B, f, pj, pt, pfa, psp, pdfa, pdfb, pok)
                if not inside:
                    sat = True
                if e > emax:
                    e, eF, eP, sat = emax, 0.0, 0.0, True
                elif e < emin:
                    e, eF, eP, sat = emin, 0.0, 0.0, True
                FS[0, k, j, i] = f
                FS[1, k, j, i] = e
                lsum += l0 * (1.0 + e) + sp
                ePs += eP
                if jac and eF != 0.0:
                    for q in range(n):
                        dA = dout[k, j, 0, q]
                        dmx = dout[k, j, 1, q]
                        dmy = dout[k, j, 2, q]
                        if q == 3 * k:
                            dA -= dfbb
                        elif q == 3 * k + 1:
                            dmy -= kbF
                        elif q == 3 * k + 2:
                            dmx += kbF
                        dl[i, q] += eF * share_terms(dA, dmx, dmy, k2, c, s)
            if i == 0:
                lk0 = lsum
            elif i == 1:
                lk1 = lsum
            else:
                lk2 = lsum
            if jac:
                for r in range(3):
                    J2[1, 3 * k + r, col] = SG[k, SG_BSU + 3 * r + i] * (l0 * ePs)
        for r in range(3):
            b = SG_BSU + 3 * r
            G[k, r] = lk0 * SG[k, b] + lk1 * SG[k, b + 1] + lk2 * SG[k, b + 2]
            if jac:
                for q in range(n):
                    J2[0, 3 * k + r, q] = l0 * (SG[k, b] * dl[0, q] + SG[k, b + 1] * dl[1, q] + SG[k, b + 2] * dl[2, q])
    return sat


@njit(cache=True)
def _solve(M, n):
    """Solve the n x n system in M[:, :n] with right-hand side M[:, n] in place (partial pivoting);
    the solution ends in M[:, n]. Returns False if singular."""
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(M[r, c]) > abs(M[p, c]):
                p = r
        if M[p, c] == 0.0:
            return False
        if p != c:
            for q in range(c, n + 1):
                M[c, q], M[p, q] = M[p, q], M[c, q]
        for r in range(c + 1, n):
            f = M[r, c] / M[c, c]
            if f != 0.0:
                for q in range(c + 1, n + 1):
                    M[r, q] -= f * M[c, q]
    for c in range(n - 1, -1, -1):
        v = M[c, n]
        for q in range(c + 1, n):
            v -= M[c, q] * M[q, n]
        M[c, n] = v / M[c, c]
    return True


# ----------------------------------------------------------------------------- pose
@njit(cache=True)
def pose(z, SG, base, FR, T, quat, p, A, Tw):
    """World pose T[p] (4, 4) of the tool frame, ``base @ T_1 @ ... @ T_K @ tool`` with the segment
    transforms of :func:`ocm.robot.kinematics.segment_transform` at z, and the tip quaternion quat[p]
    (w, x, y, z), w >= 0, by Shepperd's method (:func:`ocm.robot.kinematics.rotation_to_quaternion`).
    A, Tw: 4 x 4 scratch."""
    for i in range(4):
        for j in range(4):
            Tw[i, j] = base[i, j]
    for k in range(z.shape[0]):
        S, ux, uy = z[k, 0], z[k, 1], z[k, 2]
        t = ux * ux + uy * uy
        f1, f2 = st.bending_functions(t)
        gx, gy = f2 * ux, f2 * uy
        Tk = ((1.0 - gx * ux, -gx * uy, f1 * ux, S * gx),
              (-gx * uy, 1.0 - gy * uy, f1 * uy, S * gy),
              (-f1 * ux, -f1 * uy, 1.0 - f2 * t, S * f1))
        for i in range(4):
            for j in range(4):
                v = Tw[i, 3] if j == 3 else 0.0
                for m in range(3):
                    v += Tw[i, m] * Tk[m][j]
                A[i, j] = v
        for i in range(4):
            for j in range(4):
                Tw[i, j] = A[i, j]
    t0, t1, t2 = FR[FR_TOOL], FR[FR_TOOL + 1], FR[FR_TOOL + 2]
    for i in range(3):
        Tw[i, 3] += Tw[i, 0] * t0 + Tw[i, 1] * t1 + Tw[i, 2] * t2
    for i in range(4):
        for j in range(4):
            T[p, i, j] = Tw[i, j]
    r00, r01, r02 = Tw[0, 0], Tw[0, 1], Tw[0, 2]
    r10, r11, r12 = Tw[1, 0], Tw[1, 1], Tw[1, 2]
    r20, r21, r22 = Tw[2, 0], Tw[2, 1], Tw[2, 2]
    tr = r00 + r11 + r22
    rows = ((1 + tr, r21 - r12, r02 - r20, r10 - r01),
            (r21 - r12, 1 + 2 * r00 - tr, r01 + r10, r02 + r20),
            (r02 - r20, r01 + r10, 1 + 2 * r11 - tr, r12 + r21),
            (r10 - r01, r02 + r20, r12 + r21, 1 + 2 * r22 - tr))
    best = 0
    for m in range(1, 4):
        if rows[m][m] > rows[best][best]:
            best = m
    row = rows[best]
    norm = math.sqrt(row[0] * row[0] + row[1] * row[1] + row[2] * row[2] + row[3] * row[3])
    sign = -1.0 if row[0] / norm < 0 else 1.0
    for m in range(4):
        quat[p, m] = sign * (row[m] / norm)


@njit(cache=True)
def _rotate(fe, me, p, FR, feb, meb):
    """World force and moment of point p (rows broadcast) into the robot base frame (``f @ R``)."""
    pf = p if fe.shape[0] > 1 else 0
    pm = p if me.shape[0] > 1 else 0
    for j in range(3):
        feb[j] = fe[pf, 0] * FR[FR_RB + j] + fe[pf, 1] * FR[FR_RB + 3 + j] + fe[pf, 2] * FR[FR_RB + 6 + j]
        meb[j] = me[pm, 0] * FR[FR_RB + j] + me[pm, 1] * FR[FR_RB + 3 + j] + me[pm, 2] * FR[FR_RB + 6 + j]


# ----------------------------------------------------------------------------- FK (eq. 35)
@njit(cache=True)
def fk_points(p0, p1, P, mt, fe, me, z0, predict, tol, max_iter, SG, FR, B, LM, base, pmin, pmax,
              zl, FS, J2, T, quat, sat, info, steps):
    """FK of the points p0 <= p < p1 of P (N, 3K) (``Robot.fk``), into the outputs of :func:`fk_batch`.

    Newton on z per point from z0 ((1 or N), K, 3), with ``predict`` first one fixed-point step
    z0 <- G(z0) (no Jacobian); each point stops when its last step moves no column by more than
    ``tol``; then one evaluation at the solution for the forces, strains and Jacobians.
    """
    K = SG.shape[0]
    n = 3 * K
    Fmax = 0
    for k in range(K):
        Fmax = max(Fmax, int(SG[k, SG_F]))
    W, G, J2w, FSw, dl, PP, M, A, Tw, zp, feb, meb = work(K, Fmax)
    out, dout, fb = W[6], W[7], W[10]
    for p in range(p0, p1):
        bad = False
        for q in range(n):
            v = P[p, q]
            if not (v >= pmin and v <= pmax):
                bad = True
        if bad:
            info[p, 0] = 1
            continue
        _rotate(fe, me, p, FR, feb, meb)
        m = mt[p if mt.shape[0] > 1 else 0]
        pz = p if z0.shape[0] > 1 else 0
        for k in range(K):
            for c in range(3):
                zp[k, c] = z0[pz, k, c]
        prepare(P, p, SG, LM, B, PP)
        stage = 0 if predict else 1  # 0 predictor, 1 Newton, 2 at the solution
        dl_max = math.inf
        it = 0
        while True:
            jac = stage != 0
            if K == 1:  # (not through point_loads: passing the work tuple costs its reference counts)
                st.loads1(zp, m, feb, meb, SG, FR, jac, out, dout, fb)
            else:
                point_loads(zp, m, feb, meb, SG, FR, jac, False, W, out, dout, fb)
            s = evaluate(zp, SG, B, LM, jac, out, dout, PP, G, J2w, FSw, dl)
            if stage == 0:
                for k in range(K):
                    for c in range(3):
                        zp[k, c] = G[k, c]
                stage = 1
                continue
            if stage == 2:
                sat[p] = s
                break
            it += 1
            for r in range(n):
                for c in range(n):
                    M[r, c] = J2w[0, r, c] - (1.0 if r == c else 0.0)
                M[r, n] = -(G[r // 3, r % 3] - zp[r // 3, r % 3])
            if not _solve(M, n):
                info[p, 0] = 2
                break
            scale = 0.0
            for r in range(n):
                scale = max(scale, abs(M[r, n]) / STEP_MAX[r % 3])
            div = max(scale, 1.0)
            dl_max = 0.0
            for k in range(K):
                d0, d1, d2 = M[3 * k, n] / div, M[3 * k + 1, n] / div, M[3 * k + 2, n] / div
                zp[k, 0] += d0
                zp[k, 1] += d1
                zp[k, 2] += d2
                for i in range(3):
                    b = SG_LMAT + 3 * i
                    dl_max = max(dl_max, abs(d0 * SG[k, b] + d1 * SG[k, b + 1] + d2 * SG[k, b + 2]))
            if dl_max < tol:
                stage = 2
            elif it >= max_iter:
                info[p, 0] = 2
                break
        info[p, 1] = it
        steps[p] = dl_max
        for k in range(K):
            for c in range(3):
                zl[p, 0, k, c] = zp[k, c]
            for i in range(3):
                b = SG_LMAT + 3 * i
                zl[p, 1, k, i] = zp[k, 0] * SG[k, b] + zp[k, 1] * SG[k, b + 1] + zp[k, 2] * SG[k, b + 2]
        if info[p, 0] != 0:
            continue
        for k in range(K):
            for j in range(int(SG[k, SG_F])):
                for i in range(3):
                    FS[p, 0, k, j, i] = FSw[0, k, j, i]
                    FS[p, 1, k, j, i] = FSw[1, k, j, i]
            for i in range(3):
                if not zl[p, 1, k, i] > 0.0:
                    info[p, 0] = 3
        for r in range(n):
            for c in range(n):
                J2[p, 0, r, c] = J2w[0, r, c]
                J2[p, 1, r, c] = J2w[1, r, c]
        if info[p, 0] == 0:
            pose(zp, SG, base, FR, T, quat, p, A, Tw)


@njit(cache=True)
def fk_outputs(N, K, Fmax):
    """(zl, FS, J2, T, quat, sat, info, steps): [su, lengths] (N, 2, K, 3), [forces, strains]
    (N, 2, K, Fmax, 3), [dG/dz, dG/dP] (N, 2, 3K, 3K), T (N, 4, 4), quaternion (N, 4), saturated (N,),
    [code, iterations] (N, 2), last step (N,); the floats are views of one allocation."""
    n = 3 * K
    a, b, c = N * 2 * K * 3, N * 2 * K * Fmax * 3, N * 2 * n * n
    buf = np.zeros(a + b + c + N * 21)
    zl = buf[:a].reshape((N, 2, K, 3))
    FS = buf[a:a + b].reshape((N, 2, K, Fmax, 3))
    J2 = buf[a + b:a + b + c].reshape((N, 2, n, n))
    o = a + b + c
    T = buf[o:o + N * 16].reshape((N, 4, 4))
    quat = buf[o + N * 16:o + N * 20].reshape((N, 4))
    steps = buf[o + N * 20:o + N * 21]
    return zl, FS, J2, T, quat, np.zeros(N, dtype=np.bool_), np.zeros((N, 2), dtype=np.int64), steps


@njit(cache=True)
def _summary(sat, info, steps):
    """(largest code, most iterations, largest last step of the converged / unconverged points, any
    saturated) of a batch."""
    code = it = 0
    step = fail = 0.0
    anysat = False
    for p in range(sat.shape[0]):
        code = max(code, info[p, 0])
        it = max(it, info[p, 1])
        if info[p, 0] == 2:
            fail = max(fail, steps[p])
        elif info[p, 0] == 0:
            step = max(step, steps[p])
        anysat = anysat or sat[p]
    return code, it, step, fail, anysat


@njit(cache=True)
def fk_batch(P, mt, fe, me, z0, predict, tol, max_iter, SG, FR, B, LM, base, pmin, pmax, chunks):
    """FK of pressures P (N, 3K), :func:`fk_points` on every point.

    ``mt`` (1 or N) tool mass (kg); ``fe``, ``me`` ((1 or N), 3) world external force and moment.
    Returns the arrays of :func:`fk_outputs` (code per point: 0 converged, 1 pressure outside [pmin,
    pmax] or not finite, not solved, 2 not converged in max_iter, 3 a column length <= 0) and the
    :func:`_summary`. ``chunks`` is ignored (the signature of :func:`fk_batch_parallel`).
    """
    N, K = P.shape[0], SG.shape[0]
    Fmax = 0
    for k in range(K):
        Fmax = max(Fmax, int(SG[k, SG_F]))
    zl, FS, J2, T, quat, sat, info, steps = fk_outputs(N, K, Fmax)
    fk_points(0, N, P, mt, fe, me, z0, predict, tol, max_iter, SG, FR, B, LM, base, pmin, pmax,
              zl, FS, J2, T, quat, sat, info, steps)
    return (zl, FS, J2, T, quat, sat) + _summary(sat, info, steps)


@njit(cache=True, parallel=True)
def fk_batch_parallel(P, mt, fe, me, z0, predict, tol, max_iter, SG, FR, B, LM, base, pmin, pmax, chunks):
    """:func:`fk_batch` on numba's threads, the batch in ``chunks`` contiguous pieces."""
    N, K = P.shape[0], SG.shape[0]
    Fmax = 0
    for k in range(K):
        Fmax = max(Fmax, int(SG[k, SG_F]))
    zl, FS, J2, T, quat, sat, info, steps = fk_outputs(N, K, Fmax)
    for c in prange(chunks):
        fk_points(c * N // chunks, (c + 1) * N // chunks, P, mt, fe, me, z0, predict, tol, max_iter, SG, FR, B, LM,
                  base, pmin, pmax, zl, FS, J2, T, quat, sat, info, steps)
    return (zl, FS, J2, T, quat, sat) + _summary(sat, info, steps)


# ----------------------------------------------------------------------------- IK (eq. 36)
@njit(cache=True)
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
            # the numpy path evaluates at the lengths clipped at 1e-6 m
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
            if not _solve(M, 3):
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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
    Fmax = 0
    for k in range(K):
        Fmax = max(Fmax, int(SG[k, SG_F]))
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
        _rotate(fe, me, p, FR, feb, meb)
        for k in range(K):
            for c in range(3):
                zp[k, c] = z[p, k, c]
        value[p], gap[p] = pressures_point(zp, mt[p if mt.shape[0] > 1 else 0], feb, meb, SG, FR, B, LM, pmin, pmax,
                                           tol, reach, max_iter, W, out, dout, fb, forces, strains, P, info, p)
        bad += info[p, 0] != 0
    return P, FS, info, value, gap, bad


@njit(cache=True)
def ik_batch(target, mt, fe, me, rest, SG, FR, B, LM, base, has_tool, pmin, pmax, tol, reach, max_iter):
    """IK of tool targets (N, 3) for a one-segment robot (``Robot.ik``): configuration (su_point,
    the rest configuration where no arc reaches the target), pressures (pressures_point), pose.

    Returns su, lengths (N, 1, 3), P (N, 3), forces, strains (N, F, 3), tool position (N, 3),
    quaternion (N, 4), info (N, 5) as pressures_batch with info[:, 4] = 1 where no arc reaches the
    target, value and gap (N,) as pressures_batch, and the number of unreachable targets."""
    N = target.shape[0]
    F = int(SG[0, SG_F])
    buf = np.zeros(N * (23 + 6 * F + 16) + 59)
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
    o += 16 * N
    Ms = buf[o:o + 12].reshape((3, 4))
    zc = buf[o + 12:o + 15].reshape((1, 3))
    zero = buf[o + 15:o + 18]
    A = buf[o + 18:o + 34].reshape((4, 4))
    Tw = buf[o + 34:o + 50].reshape((4, 4))
    feb, meb = buf[o + 50:o + 53], buf[o + 53:o + 56]
    zp = buf[o + 56:o + 59].reshape((1, 3))
    info = np.zeros((N, 5), dtype=np.int64)
    W = st.load_work(1, F)
    lw, dlw, fb = W[6], W[7], W[10]
    bad = 0
    for p in range(N):
        ok = su_point(target, p, SG, FR, base, has_tool, W, su, Ms, zc, zero)
        if not ok:
            for c in range(3):
                su[p, 0, c] = rest[0, c]
        for c in range(3):
            zp[0, c] = su[p, 0, c]
        _rotate(fe, me, p, FR, feb, meb)
        value[p], gap[p] = pressures_point(zp, mt[p if mt.shape[0] > 1 else 0], feb, meb, SG, FR, B, LM, pmin, pmax,
                                           tol, reach, max_iter, W, lw, dlw, fb, forces, strains, P, info, p)
        info[p, 4] = 0 if ok else 1
        bad += info[p, 0] != 0 or not ok
        # lengths, and the pose of the configuration (lengths clipped at 1e-9 m, as the numpy path)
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
    return su, lengths, P, forces[:, 0], strains[:, 0], pos, quat, info, value, gap, bad


# ----------------------------------------------------------------------------- holding a payload
@njit(cache=True)
def hold_batch(masses, fe, rest, SG, FR, B, LM, pmin, pmax):
    """Straight robot at rest under tool masses (n,) and the world force fe (1, 3) (``Robot._check_hold``):
    flags (n, K, 2): an OCM beyond strain_max at pmin / below strain_min at pmax, and the largest column
    force (n, K)."""
    N, K = masses.shape[0], SG.shape[0]
    Fmax = 0
    for k in range(K):
        Fmax = max(Fmax, int(SG[k, SG_F]))
    flags = np.zeros((N, K, 2), dtype=np.bool_)
    fmax = np.full((N, K), -math.inf)
    forces = np.zeros((K, Fmax, 3))
    W = st.load_work(K, Fmax)
    out, dout, fb = W[6], W[7], W[10]
    feb = np.zeros(3)
    meb = np.zeros(3)
    _rotate(fe, np.zeros((1, 3)), 0, FR, feb, meb)
    for p in range(N):
        forces_at(rest, masses[p], feb, meb, SG, FR, B, LM, W, out, dout, fb, forces)
        for k in range(K):
            li = int(SG[k, SG_LUT])
            for j in range(int(SG[k, SG_F])):
                for i in range(3):
                    f = forces[k, j, i]
                    fmax[p, k] = max(fmax[p, k], f)
                    if strain(LM, li, B, f, pmin)[0] > SG[k, SG_EMAX]:
                        flags[p, k, 0] = True
                    if strain(LM, li, B, f, pmax)[0] < SG[k, SG_EMIN]:
                        flags[p, k, 1] = True
    return flags, fmax
