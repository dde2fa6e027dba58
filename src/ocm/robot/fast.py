"""Compiled (numba) kernels of the manipulator model: FK (eq. 35), the hold check, column forces
and the pressure Jacobian; the production path of :class:`ocm.robot.model.Robot`, on every
segment's :class:`ocm.lut.ActuatorLUT` (with bending tables):

* the LUT queries the model needs (``strain`` with its exact derivatives, ``force``, ``moment``,
  ``pressure``, all with ``clamp=True``) are the compiled evaluators of :mod:`ocm.lut_kernels`,
  the same ones behind the LUT's own methods;
* the load geometry is :func:`ocm.robot.statics.point_loads` (also behind statics.floor_loads) with
  its exact derivatives, so the Newton Jacobian of the FK is analytic (the backbone force
  linearised in S with its exact stiffness and the OCM bending stiffness frozen per step);
* Newton's method per point, started (without ``z0``) by one fixed-point step from the rest
  configuration; each point stops when its own last step moves no column by more than ``tol``;
  batches of at least PARALLEL_MIN points run in contiguous chunks on :mod:`ocm.threads`' pool (the
  kernels release the GIL; identical results: every point is solved on its own, :func:`in_parts`);
* the IK kernels (the closed-form configuration of a tool position, the per-column least-pressure
  solve) are in :mod:`ocm.robot.fast_ik`, on the helpers here.

Kernels take packed constants: ``SG``/``FR`` of :mod:`ocm.robot.statics`, the LUT blob ``B`` and
the LUT rows ``LM`` of :mod:`ocm.lut_kernels`. Batch arguments with a leading dimension 1 broadcast over the batch.
"""

from __future__ import annotations

import math

import numpy as np

from ocm import lut_kernels as lk
from ocm import threads
from ocm.compiling import njit
from ocm.lut_kernels import force, moment, strain, strain_f, strain_p
from ocm.robot import kinematics as kin
from ocm.robot import statics as st
from ocm.robot.statics import (
    FR_RB,
    FR_TOOL,
    SG_BACKBONE,
    SG_BSU,
    SG_COS,
    SG_EMAX,
    SG_EMIN,
    SG_F,
    SG_K2,
    SG_L0,
    SG_LMAT,
    SG_LUT,
    SG_SIN,
    SG_SPACER,
    point_loads,
    share_terms,
)

PSI_MIN = 1e-4  # rad: M_B / psi is evaluated at max(psi, PSI_MIN) (M_B is linear near 0)
STEP_MAX = (0.02, 0.2, 0.2)  # FK Newton step limits per segment coordinate (S, ux, uy): m, rad, rad
FD_STEP = 1e-7  # m and rad: central-difference step of the LUT's passive terms in jacobian_batch

#: batches at least this large run in parts on ocm.threads' pool (:func:`in_parts`)
PARALLEL_MIN = 512
#: contiguous chunks per thread of a threaded batch (:func:`ocm.threads.map_parts`): the points'
#: Newton costs differ over a pressure grid (the 16^3 sweep's first eighth costs 1.6x another)
CHUNKS = 4


def in_parts(kernel, args, rows, parts=None) -> list:
    """[kernel(*args) on each contiguous chunk], in order, of a batch whose points are ``args[0]``'s
    rows: the arguments at the indices ``rows`` (leading dimension 1, broadcast, or the batch's; each
    C-contiguous and writable, :func:`~ocm.compiling.kernel_array`) are sliced per chunk. The chunks
    are :func:`ocm.threads.map_parts`' (one below PARALLEL_MIN points, else CHUNKS per thread;
    ``parts``: that many threads)."""

    def run(a, b):
        return kernel(*(x[a:b] if i in rows and x.shape[0] != 1 else x for i, x in enumerate(args)))

    return threads.map_parts(run, args[0].shape[0], PARALLEL_MIN, parts, CHUNKS)


# ----------------------------------------------------------------------------- LUT evaluation
def usable(lut) -> bool:
    """Whether ``lut`` can be evaluated by the compiled kernels (an ActuatorLUT with bending tables)."""
    packed = getattr(lut, "packed", None)
    return packed is not None and packed[1][lk.L_HASB] != 0.0


def pack_luts(luts):
    """(B, LM): the coefficient blob and one row of grid parameters per LUT (:mod:`ocm.lut_kernels`)."""
    return lk.pack_luts([lut.packed for lut in luts])


# ----------------------------------------------------------------------------- statics at a point
@njit(cache=True, _nrt=False)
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
def work(SG):
    """Work arrays of the point kernels for the K segments of SG (views of one allocation besides
    statics.load_work(K, Fmax)): the load work tuple W and its views (lw, dlw, fb) = W[6], W[7], W[10],
    and, for :func:`evaluate`, G (K, 3), [dG/dz, dG/dP] (2, 3K, 3K), [forces, strains] (2, K, Fmax, 3),
    dl/dz (3, 3K), the pressure parts of the columns (3K, 7), the Newton system (3K, 3K + 1), for
    :func:`pose` two 4 x 4, and the current z (K, 3), f_ext, m_ext (3,)."""
    K, Fmax = SG.shape[0], st.max_floors(SG)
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
    W = st.load_work(K, Fmax)
    return W, W[6], W[7], W[10], G, J2, FS, dl, PP, M, A, Tw, zp, feb, meb


@njit(cache=True, _nrt=False)
def prepare(P, p, SG, LM, B, PP):
    """Pressure parts (:func:`strain_p`) of every column of point p of P (N, 3K) into PP (3K, 7)."""
    for k in range(SG.shape[0]):
        li = int(SG[k, SG_LUT])
        for i in range(3):
            c = 3 * k + i
            j, t, fa, span, dfa, dfb, okP = strain_p(LM, li, B, P[p, c])
            PP[c, 0], PP[c, 1], PP[c, 2], PP[c, 3] = j, t, fa, span
            PP[c, 4], PP[c, 5], PP[c, 6] = dfa, dfb, 1.0 if okP else 0.0


@njit(cache=True, _nrt=False)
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


@njit(cache=True, _nrt=False)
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


@njit(cache=True, _nrt=False)
def solve_in_place(M, n):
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
@njit(cache=True, _nrt=False)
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
        f1, f2 = kin.bending_f12(t)
        R = kin.arc_rotation(ux, uy, t, f1, f2)
        pk = kin.arc_position(S, ux, uy, f1, f2)
        for i in range(4):
            for j in range(4):
                v = Tw[i, 3] if j == 3 else 0.0
                for m in range(3):
                    v += Tw[i, m] * (pk[m] if j == 3 else R[3 * m + j])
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


@njit(cache=True, _nrt=False)
def rotate_to_base(fe, me, p, FR, feb, meb):
    """World force and moment of point p (rows broadcast) into the robot base frame (``f @ R``)."""
    pf = p if fe.shape[0] > 1 else 0
    pm = p if me.shape[0] > 1 else 0
    for j in range(3):
        feb[j] = fe[pf, 0] * FR[FR_RB + j] + fe[pf, 1] * FR[FR_RB + 3 + j] + fe[pf, 2] * FR[FR_RB + 6 + j]
        meb[j] = me[pm, 0] * FR[FR_RB + j] + me[pm, 1] * FR[FR_RB + 3 + j] + me[pm, 2] * FR[FR_RB + 6 + j]


@njit(cache=True, _nrt=False)
def load_point(z, fe, me, p, FR, zp, feb, meb):
    """Point p of a batch into the work arrays: its configuration z[p] ((1 or N), K, 3, rows broadcast)
    into zp (K, 3), its world force and moment into the base frame (:func:`rotate_to_base`)."""
    rotate_to_base(fe, me, p, FR, feb, meb)
    pz = p if z.shape[0] > 1 else 0
    for k in range(zp.shape[0]):
        for c in range(3):
            zp[k, c] = z[pz, k, c]


# ----------------------------------------------------------------------------- FK (eq. 35)
@njit(cache=True)
def fk_points(P, mt, fe, me, z0, predict, tol, max_iter, SG, FR, B, LM, base, pmin, pmax,
              zl, FS, J2, T, quat, sat, info, steps):
    """FK of every point of P (N, 3K) (``Robot.fk``), into the outputs of :func:`fk_batch`.

    Newton on z per point from z0 ((1 or N), K, 3), with ``predict`` first one fixed-point step
    z0 <- G(z0) (no Jacobian); each point stops when its last step moves no column by more than
    ``tol``; then one evaluation at the solution for the forces, strains and Jacobians.
    """
    K = SG.shape[0]
    n = 3 * K
    W, out, dout, fb, G, J2w, FSw, dl, PP, M, A, Tw, zp, feb, meb = work(SG)
    for p in range(P.shape[0]):
        bad = False
        for q in range(n):
            v = P[p, q]
            if not (v >= pmin and v <= pmax):
                bad = True
        if bad:
            info[p, 0] = 1
            continue
        load_point(z0, fe, me, p, FR, zp, feb, meb)
        m = mt[p if mt.shape[0] > 1 else 0]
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
            if not solve_in_place(M, n):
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


@njit(cache=True, _nrt=False)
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


@njit(cache=True, nogil=True)
def fk_batch(P, mt, fe, me, z0, predict, tol, max_iter, SG, FR, B, LM, base, pmin, pmax):
    """FK of pressures P (N, 3K), :func:`fk_points` on every point.

    ``mt`` (1 or N) tool mass (kg); ``fe``, ``me`` ((1 or N), 3) world external force and moment;
    ``z0`` ((1 or N), K, 3) start configurations. Returns the arrays of :func:`fk_outputs` (code per
    point: 0 converged, 1 pressure outside [pmin, pmax] or not finite, not solved, 2 not converged in
    max_iter, 3 a column length <= 0) and the :func:`_summary`.
    """
    N, K = P.shape[0], SG.shape[0]
    Fmax = st.max_floors(SG)
    zl, FS, J2, T, quat, sat, info, steps = fk_outputs(N, K, Fmax)
    fk_points(P, mt, fe, me, z0, predict, tol, max_iter, SG, FR, B, LM, base, pmin, pmax,
              zl, FS, J2, T, quat, sat, info, steps)
    return (zl, FS, J2, T, quat, sat) + _summary(sat, info, steps)


def fk_run(*args, parts=None):
    """:func:`fk_batch` (same arguments and results) on :func:`in_parts`: the parts' arrays joined,
    their summaries combined as :func:`_summary` of the whole batch."""
    out = in_parts(fk_batch, args, (0, 1, 2, 3, 4), parts)
    if len(out) == 1:
        return out[0]
    arrays = tuple(np.concatenate(z) for z in zip(*(o[:6] for o in out)))
    code, it, step, fail = (max(o[i] for o in out) for i in range(6, 10))
    return arrays + (code, it, step, fail, any(o[10] for o in out))


# ----------------------------------------------------------------------------- statics and Jacobians at given z
@njit(cache=True)
def forces_batch(z, mt, fe, me, SG, FR, B, LM):
    """Column forces (N, K, Fmax, 3) (N, push positive) at configurations z (N, K, 3) under tool masses
    mt (1 or N) and world f_ext, m_ext ((1 or N), 3) (``Robot.column_forces``)."""
    N, K = z.shape[0], SG.shape[0]
    Fmax = st.max_floors(SG)
    W = st.load_work(K, Fmax)
    forces = np.zeros((N, K, Fmax, 3))
    feb = np.zeros(3)
    meb = np.zeros(3)
    for p in range(N):
        rotate_to_base(fe, me, p, FR, feb, meb)
        forces_at(z[p], mt[p if mt.shape[0] > 1 else 0], feb, meb, SG, FR, B, LM, W, W[6], W[7], W[10], forces[p])
    return forces


@njit(cache=True)
def jacobian_batch(z, P, mt, fe, me, SG, FR, B, LM):
    """[dG/dz, dG/dP] (N, 2, 3K, 3K) of the FK map (eq. 35) at configurations z (N, K, 3) and pressures
    P (N, 3K) (``Robot.jacobian``): the Newton Jacobian of :func:`evaluate` with the passive terms'
    full derivatives (backbone force and OCM bending stiffness by central differences of
    :func:`passive`, step FD_STEP) added to the floor loads' exact ones."""
    N, K = z.shape[0], SG.shape[0]
    n = 3 * K
    W, out, dout, fb, G, J2w, FSw, dl, PP, M, A, Tw, zp, feb, meb = work(SG)
    J = np.zeros((N, 2, n, n))
    for p in range(N):
        load_point(z, fe, me, p, FR, zp, feb, meb)
        prepare(P, p, SG, LM, B, PP)
        point_loads(zp, mt[p if mt.shape[0] > 1 else 0], feb, meb, SG, FR, True, False, W, out, dout, fb)
        for k in range(K):
            F = int(SG[k, SG_F])
            dfbb = passive(zp, k, SG, LM, B)[1]
            for c in range(3):  # segment k's passive terms depend on its own z only
                v = zp[k, c]
                zp[k, c] = v + FD_STEP
                fa, _, ka = passive(zp, k, SG, LM, B)
                zp[k, c] = v - FD_STEP
                fm, _, km = passive(zp, k, SG, LM, B)
                zp[k, c] = v
                dF = (fa - fm) / (2.0 * FD_STEP) - (dfbb if c == 0 else 0.0)  # evaluate subtracts dfbb itself
                dk = (ka - km) / (2.0 * FD_STEP) / F
                for j in range(F):
                    dout[k, j, 0, 3 * k + c] -= dF
                    dout[k, j, 1, 3 * k + c] += dk * zp[k, 2]
                    dout[k, j, 2, 3 * k + c] -= dk * zp[k, 1]
        evaluate(zp, SG, B, LM, True, out, dout, PP, G, J2w, FSw, dl)
        for i in range(2):
            for r in range(n):
                for c in range(n):
                    J[p, i, r, c] = J2w[i, r, c]
    return J


# ----------------------------------------------------------------------------- holding a payload
@njit(cache=True)
def hold_batch(masses, fe, rest, SG, FR, B, LM, pmin, pmax):
    """Straight robot at rest under tool masses (n,) and the world force fe (1, 3) (``Robot._check_hold``):
    flags (n, K, 2): an OCM beyond strain_max at pmin / below strain_min at pmax, and the largest column
    force (n, K)."""
    N, K = masses.shape[0], SG.shape[0]
    Fmax = st.max_floors(SG)
    flags = np.zeros((N, K, 2), dtype=np.bool_)
    fmax = np.full((N, K), -math.inf)
    forces = np.zeros((K, Fmax, 3))
    W = st.load_work(K, Fmax)
    out, dout, fb = W[6], W[7], W[10]
    feb = np.zeros(3)
    meb = np.zeros(3)
    rotate_to_base(fe, np.zeros((1, 3)), 0, FR, feb, meb)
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
