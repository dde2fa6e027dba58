"""Compiled kernels of the dynamic model: body positions, the potential and one integration step.

Generalised coordinates: the three column lengths ``l`` (m) of one segment; ``z = (S, ux, uy) =
B l`` (eq. 26, ``B`` the segment's ``su_matrix``). Every body is a point mass on the
constant-curvature arc (as in the statics, :mod:`ocm.robot.statics`) at arc fraction ``alpha``
with an offset ``o`` in its frame (the tool point). The potential ``W(l)`` (docs/model.md section
11, "Potential") is the sum of the columns' OCM energy and pressure part (isothermal gas in a
chamber of fixed content, or a held gauge pressure), the backbone's OCM energy, the OCMs' bending
energy, the strain stops and gravity; a constant bias force (:func:`pin`) puts its equilibria at
eq. 35's floor-by-floor statics (:func:`fk_force`, the FK's). The step is a discrete-gradient rule
(Gonzalez) (section 11, "Integration"). Packed constants: ``prm`` (indices ``P_*``), the OCM map table ``T``
(:mod:`ocm.dynamics.maps`), bodies ``bod`` (rows: alpha, o_x, o_y, o_z, mass). SI units.
"""

from __future__ import annotations

import math

import numpy as np

from ocm.compiling import njit
from ocm.dynamics.maps import map_eval
from ocm.lut_kernels import L_P0, strain_f, strain_p
from ocm.robot.fast import passive
from ocm.robot.kinematics import bending_dt, bending_f12, bending_f34
from ocm.robot.statics import SG_COS, SG_K2, SG_LUT, SG_SIN, loads1, share_terms

# ----------------------------------------------------------------------------- packed constants
P_F, P_L0, P_SPACER, P_BACKBONE, P_KBEND, P_KSTOP, P_EMIN, P_EMAX = range(8)
P_B = 8  # su_matrix, 9 values row major
P_G = 17  # gravity in the base frame (3)
P_SCALE = 20  # per-column rest-length scale (3)
P_GAIN = 23  # per-column pressure-area gain (3)
P_VREST, P_VDEAD, P_PATM = 26, 27, 28
P_LO, P_STEP = 29, 30  # the map table's strain grid
P_SIZE = 31


@njit(cache=True)
def arc_point(alpha, ox, oy, oz, S, ux, uy, out, J):
    """Position (base frame, m) of the point at arc fraction ``alpha`` with offset ``o`` in its
    frame, for configuration ``z = (S, ux, uy)``, into ``out`` (3,); its Jacobian d/dz into ``J`` (9,),
    row major.

    The sub-arc ``(alpha S, alpha u)`` ends at ``alpha S (f2 alpha ux, f2 alpha uy, f1)``, rotated
    by ``R = I + f1 [w]x + f2 [w]x^2``, ``w = alpha (-uy, ux, 0)`` (:func:`ocm.robot.segment.tool_position`)."""
    a = alpha
    t = a * a * (ux * ux + uy * uy)
    f1, f2 = bending_f12(t)
    f3, f4 = bending_f34(t, f1, f2)
    d1, d2 = bending_dt(f2, f3, f4)
    wx, wy = -a * uy, a * ux
    # w x o and w x (w x o), w = (wx, wy, 0)
    c1 = (wy * oz, -wx * oz, wx * oy - wy * ox)
    c2 = (wy * c1[2], -wx * c1[2], wx * c1[1] - wy * c1[0])
    out[0] = a * S * f2 * a * ux + ox + f1 * c1[0] + f2 * c2[0]
    out[1] = a * S * f2 * a * uy + oy + f1 * c1[1] + f2 * c2[1]
    out[2] = a * S * f1 + oz + f1 * c1[2] + f2 * c2[2]
    for k in range(3):
        dS = 1.0 if k == 0 else 0.0
        dux = 1.0 if k == 1 else 0.0
        duy = 1.0 if k == 2 else 0.0
        dt = 2.0 * a * a * (ux * dux + uy * duy)
        df1, df2 = d1 * dt, d2 * dt
        dwx, dwy = -a * duy, a * dux
        e1 = (dwy * oz, -dwx * oz, dwx * oy - dwy * ox)  # dw x o
        # d(w x (w x o)) = dw x c1 + w x e1
        e2 = (dwy * c1[2] + wy * e1[2], -dwx * c1[2] - wx * e1[2],
              dwx * c1[1] - dwy * c1[0] + wx * e1[1] - wy * e1[0])
        J[k] = (a * dS * f2 * a * ux + a * S * (df2 * a * ux + f2 * a * dux)
                   + df1 * c1[0] + f1 * e1[0] + df2 * c2[0] + f2 * e2[0])
        J[3 + k] = (a * dS * f2 * a * uy + a * S * (df2 * a * uy + f2 * a * duy)
                   + df1 * c1[1] + f1 * e1[1] + df2 * c2[1] + f2 * e2[1])
        J[6 + k] = a * dS * f1 + a * S * df1 + df1 * c1[2] + f1 * e1[2] + df2 * c2[2] + f2 * e2[2]


@njit(cache=True)
def column_strain(l_i, i, prm):
    """Mean OCM strain of column ``i`` at length ``l_i`` (m): ``(l/F - spacer)/(l0 s_i) - 1``."""
    return (l_i / prm[P_F] - prm[P_SPACER]) / (prm[P_L0] * prm[P_SCALE + i]) - 1.0


@njit(cache=True)
def stop_spring(l_i, i, prm):
    """(energy J, force N, stiffness N/m) of column ``i``'s strain stops at length ``l_i`` (m): a
    one-sided spring of ``P_KSTOP`` beyond the lengths of the strain limits ``strain_min/max``."""
    F, l0s, sp, k = prm[P_F], prm[P_L0] * prm[P_SCALE + i], prm[P_SPACER], prm[P_KSTOP]
    over = l_i - F * (l0s * (1.0 + prm[P_EMAX]) + sp)
    if over <= 0.0:
        over = min(l_i - F * (l0s * (1.0 + prm[P_EMIN]) + sp), 0.0)
    return 0.5 * k * over * over, k * over, (k if over != 0.0 else 0.0)


@njit(cache=True)
def chamber_volume(l_i, i, prm, T):
    """Volume (m^3) of channel ``i``'s chambers at column length ``l_i``: the dead volume, ``F`` rest
    volumes and the volume change ``g F s l0 int_0^eps A`` (maps)."""
    F = prm[P_F]
    ia = map_eval(T, prm[P_LO], prm[P_STEP], column_strain(l_i, i, prm), 1)[2]
    return prm[P_VDEAD] + F * prm[P_VREST] + prm[P_GAIN + i] * F * prm[P_SCALE + i] * prm[P_L0] * ia


@njit(cache=True)
def potential(l, p, gas, prm, T, bod, grad, wk):
    """Potential ``W(l)`` (J) at column lengths ``l`` (3,) and its gradient into ``grad`` (3,) (N).

    ``gas``: ``p`` holds the chambers' gas contents ``c = P_abs V`` (Pa m^3, isothermal, valves
    shut during the evaluation); else ``p`` holds held gauge pressures (Pa). ``wk`` (12,) work
    space. Returns W."""
    F, l0, sp = prm[P_F], prm[P_L0], prm[P_SPACER]
    lo, step = prm[P_LO], prm[P_STEP]
    W = 0.0
    for i in range(3):
        s = prm[P_SCALE + i]
        g = prm[P_GAIN + i]
        eps = column_strain(l[i], i, prm)
        f0, _, i0 = map_eval(T, lo, step, eps, 0)
        a, _, ia = map_eval(T, lo, step, eps, 1)
        dV = g * F * s * l0 * ia
        W += -F * s * l0 * i0
        if gas:
            Vref = prm[P_VDEAD] + F * prm[P_VREST]
            V = chamber_volume(l[i], i, prm, T)
            c = p[i]
            W += -c * math.log(V / Vref) + prm[P_PATM] * dV
            P = c / V - prm[P_PATM]
        else:
            P = p[i]
            W -= P * dV
        grad[i] = -f0 - P * g * a
        w_stop, f_stop, _ = stop_spring(l[i], i, prm)
        W += w_stop
        grad[i] += f_stop
    S = prm[P_B] * l[0] + prm[P_B + 1] * l[1] + prm[P_B + 2] * l[2]
    ux = prm[P_B + 3] * l[0] + prm[P_B + 4] * l[1] + prm[P_B + 5] * l[2]
    uy = prm[P_B + 6] * l[0] + prm[P_B + 7] * l[1] + prm[P_B + 8] * l[2]
    gS = 0.0
    if prm[P_BACKBONE] > 0.0:
        eb = (S / F - sp) / l0 - 1.0
        fb, _, ib = map_eval(T, lo, step, eb, 0)
        W += -F * l0 * ib
        gS -= fb
    kb = prm[P_KBEND]
    W += 0.5 * kb * (ux * ux + uy * uy)
    gx_, gy_ = kb * ux, kb * uy
    pos = wk[0:3]
    J = wk[3:12]
    gx, gy, gzz = prm[P_G], prm[P_G + 1], prm[P_G + 2]
    for b in range(bod.shape[0]):
        m = bod[b, 4]
        arc_point(bod[b, 0], bod[b, 1], bod[b, 2], bod[b, 3], S, ux, uy, pos, J)
        W -= m * (gx * pos[0] + gy * pos[1] + gzz * pos[2])
        gS -= m * (gx * J[0] + gy * J[3] + gzz * J[6])
        gx_ -= m * (gx * J[1] + gy * J[4] + gzz * J[7])
        gy_ -= m * (gx * J[2] + gy * J[5] + gzz * J[8])
    for i in range(3):
        grad[i] += prm[P_B + i] * gS + prm[P_B + 3 + i] * gx_ + prm[P_B + 6 + i] * gy_
    return W


# ----------------------------------------------------------------------------- eq. 35 statics
# The generalised force of eq. 35's floor-by-floor statics on the three column lengths.
#
# What :func:`pin` solves for the dynamic model's equilibria (docs/model.md section 11, "Statics"): at column
# lengths ``l`` (m, ``z = B l``) the floor loads of :func:`ocm.robot.statics.loads1` (gravity on
# the bodies above each floor's base plate, the tool force), the backbone force and the OCMs'
# secant bending stiffness of :func:`ocm.robot.fast.passive` and eq. 29's sharing
# (:func:`ocm.robot.statics.share_terms`) give every floor's column force ``f_ij(z)``, exactly as
# the FK does. Column i, its floors in series, is at rest under those loads at the length
# ``G_i = sum_j [l0 s_i (1 + eps(f_ij, g_i P_i)) + spacer]`` (eq. 33 through the LUT, eq. 34). The
# force on the column is the uniform shift ``tau_i`` of its floors' loads that would make them sum
# to the actual length::
#
#     sum_j [l0 s_i (1 + eps(f_ij + tau_i, g_i P_i)) + spacer] = l_i,      Q_i = -tau_i
#
# (``Q`` the load minus the OCMs' push, the sign of ``grad W`` above: the column is pushed back
# toward ``G_i``). ``tau_i`` by one Newton step from 0, ``tau_i = (l_i - G_i)/(dG_i/dtau)`` (the
# length mismatch over the column's compliance): zero exactly where ``l = G(l)``, the FK's fixed
# point (eq. 35), with the exact ``tau``'s derivative there. It is not the gradient of a potential
# (docs/model.md section 11 quantifies by how much), which is why the dynamics integrate the
# potential and only pin its equilibrium here. ``s_i``, ``g_i``: the twin's rest-length scale and
# pressure-area gain (1 for the model). The strain stops are the potential's one-sided springs on
# the column length. Below the table's lowest pressure (a shut chamber expanded past it) the force
# extends affinely in P with the maps' area,
# ``F_A(eps, P) = F_A(eps, P_lo) + (P - P_lo) A(eps)``, at the column's mean strain. SI units.

@njit(cache=True)
def fk_force(l, p, gas, f_base, prm, T, bod, fkc, Q):
    """``Q`` (3,) N, the eq. 35 generalised force (module docstring) at column lengths ``l`` (3,) m.

    ``p``: held gauge pressures (Pa) or, with ``gas``, chamber contents ``c = P_abs V`` (Pa m^3);
    ``f_base`` (3,) a force at the tool point (base frame, N); ``prm``, ``T``, ``bod`` the packed
    constants above (the tool + payload mass is the last body's); ``fkc = (SG, FR, LM, LB, z, me,
    out, dout, fb)``: the robot's FK constants (:mod:`ocm.robot.statics`, :mod:`ocm.robot.fast`),
    ``z`` (1, 3) and ``me`` (3,) zeros work, ``out``, ``dout``, ``fb`` of
    :func:`ocm.robot.statics.load_work`."""
    SG, FR, LM, LB, z, me, out, dout, fb = fkc
    F = int(prm[P_F])
    l0, sp = prm[P_L0], prm[P_SPACER]
    for r in range(3):
        z[0, r] = prm[P_B + 3 * r] * l[0] + prm[P_B + 3 * r + 1] * l[1] + prm[P_B + 3 * r + 2] * l[2]
    loads1(z, bod[bod.shape[0] - 1, 4], f_base, me, SG, FR, False, out, dout, fb)
    fbb, _, kb = passive(z, 0, SG, LM, LB)
    mxp, myp = kb * z[0, 2] / F, kb * z[0, 1] / F
    k2, li = SG[0, SG_K2], int(SG[0, SG_LUT])
    for i in range(3):
        s, g = prm[P_SCALE + i], prm[P_GAIN + i]
        P = p[i] / chamber_volume(l[i], i, prm, T) - prm[P_PATM] if gas else p[i]
        Pe = g * P
        eps = column_strain(l[i], i, prm)
        shift = 0.0
        if Pe < LM[li, L_P0]:  # below the table (a closed chamber expanded): affine in P, as the maps
            shift = (Pe - LM[li, L_P0]) * map_eval(T, prm[P_LO], prm[P_STEP], eps, 1)[0]
            Pe = LM[li, L_P0]
        jj, tt, fa, span, dfa, dfb, okP = strain_p(LM, li, LB, Pe)
        c, sn = SG[0, SG_COS + i], SG[0, SG_SIN + i]
        h, dh = -l[i], 0.0
        for j in range(F):
            f = share_terms(out[0, j, 0] - fbb, out[0, j, 1] + mxp, out[0, j, 2] - myp, k2, c, sn) - shift
            e, eF, _, _ = strain_f(LM, li, LB, f, jj, tt, fa, span, dfa, dfb, okP)
            h += l0 * s * (1.0 + e) + sp
            dh += l0 * s * eF
        if not dh < 0.0:  # every floor outside the table: the maps' slope at the mean strain
            lo, st_ = prm[P_LO], prm[P_STEP]
            k = -(map_eval(T, lo, st_, eps, 0)[1] + Pe * map_eval(T, lo, st_, eps, 1)[1])
            dh = -F * l0 * s / max(k, 1.0)
        tau = -h / dh
        Q[i] = -tau + stop_spring(l[i], i, prm)[1]


@njit(cache=True)
def generalised_force(l, f_base, prm, tool, Q, wk):
    """Generalised force (N) on ``l`` of a force ``f_base`` (3,) in the base frame at the tool
    point (``tool`` = (alpha, o_x, o_y, o_z)): ``Q = B^T J^T f``, into ``Q`` (3,); ``wk`` (12,) work.
    Returns the force's potential ``-f . x_tool`` (J; its gradient is ``-Q``)."""
    if f_base[0] == 0.0 and f_base[1] == 0.0 and f_base[2] == 0.0:
        Q[0] = Q[1] = Q[2] = 0.0
        return 0.0
    S = prm[P_B] * l[0] + prm[P_B + 1] * l[1] + prm[P_B + 2] * l[2]
    ux = prm[P_B + 3] * l[0] + prm[P_B + 4] * l[1] + prm[P_B + 5] * l[2]
    uy = prm[P_B + 6] * l[0] + prm[P_B + 7] * l[1] + prm[P_B + 8] * l[2]
    pos = wk[0:3]
    J = wk[3:12]
    arc_point(tool[0], tool[1], tool[2], tool[3], S, ux, uy, pos, J)
    for i in range(3):
        acc = 0.0
        for k in range(3):
            jk = J[k] * f_base[0] + J[3 + k] * f_base[1] + J[6 + k] * f_base[2]
            acc += prm[P_B + 3 * k + i] * jk
        Q[i] = acc
    return -(f_base[0] * pos[0] + f_base[1] * pos[1] + f_base[2] * pos[2])


@njit(cache=True)
def column_stiffness(l, p, gas, prm, T, out):
    """Diagonal column stiffness d(grad W)_i/dl_i (N/m) without gravity and backbone (the
    integration's Newton matrix), into ``out`` (3,)."""
    F, l0 = prm[P_F], prm[P_L0]
    for i in range(3):
        s, g = prm[P_SCALE + i], prm[P_GAIN + i]
        deps = 1.0 / (F * l0 * s)
        eps = column_strain(l[i], i, prm)
        _, df0, _ = map_eval(T, prm[P_LO], prm[P_STEP], eps, 0)
        a, da, _ = map_eval(T, prm[P_LO], prm[P_STEP], eps, 1)
        if gas:
            V = chamber_volume(l[i], i, prm, T)
            P = p[i] / V - prm[P_PATM]
            k = -(df0 + P * g * da) * deps + (p[i] / (V * V)) * (g * a) ** 2
        else:
            k = -(df0 + p[i] * g * da) * deps
        k += stop_spring(l[i], i, prm)[2]
        out[i] = max(k, 0.0)


@njit(cache=True)
def solve3(A, b, x):
    """``x = A^-1 b`` for a 3x3 ``A`` (Cramer's rule; the step matrices are symmetric positive definite)."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    c10 = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    c11 = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    c12 = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    c20 = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    c21 = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    c22 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    x[0] = (c00 * b[0] + c10 * b[1] + c20 * b[2]) / det
    x[1] = (c01 * b[0] + c11 * b[1] + c21 * b[2]) / det
    x[2] = (c02 * b[0] + c12 * b[1] + c22 * b[2]) / det


@njit(cache=True)
def dg_step(l, v, p, gas, f_base, bias, dt, M, D, prm, T, bod, tool, tol, max_iter):
    """One step of ``M l'' + D l' + grad V(l) = 0``, ``V = W - f . x_tool - bias . l``: updates ``l``,
    ``v`` (3,) in place; returns the Newton iterations used (``max_iter + 1`` if not converged).

    ``f_base`` (3,) N: a force at the tool point (base frame), constant over the step; ``bias`` (3,)
    N: a constant generalised force (:func:`pin`'s, which puts the equilibria at eq. 35's; zeros for
    the bare potential). ``l1 = l0 + dt (v0 + v1)/2``, ``M (v1 - v0) = -dt gbar - dt D (v0 + v1)/2``,
    ``gbar`` the discrete gradient of ``V``: ``gt + (V(l1) - V(l0) - gt . dl) dl / |dl|^2``, ``gt =
    (grad V(l0) + grad V(l1))/2`` (the trapezoidal form of Gonzalez's: one potential evaluation per
    Newton iteration). With ``D = 0`` the energy ``v.M v/2 + V`` is conserved exactly; a quadratic
    ``V`` gives the implicit midpoint rule (section 11)."""
    buf = np.empty(27)
    g0, gm, g1, Q = buf[0:3], buf[3:6], buf[6:9], buf[9:12]
    kd, mid, l1, R, delta = buf[12:15], buf[15:18], buf[18:21], buf[21:24], buf[24:27]
    wk = np.empty(12)
    A = np.empty((3, 3))
    # V and its gradient at l0; the predictor: the explicit acceleration there
    V0 = potential(l, p, gas, prm, T, bod, g0, wk) + generalised_force(l, f_base, prm, tool, Q, wk)
    for i in range(3):
        V0 -= bias[i] * l[i]
        g0[i] -= Q[i] + bias[i]
        R[i] = -g0[i] - (D[i, 0] * v[0] + D[i, 1] * v[1] + D[i, 2] * v[2])
    solve3(M, R, delta)
    for i in range(3):
        l1[i] = l[i] + dt * v[i] + 0.5 * dt * dt * delta[i]
    it = 0
    while it < max_iter:
        it += 1
        dl0, dl1, dl2 = l1[0] - l[0], l1[1] - l[1], l1[2] - l[2]
        V1 = potential(l1, p, gas, prm, T, bod, g1, wk) + generalised_force(l1, f_base, prm, tool, Q, wk)
        for i in range(3):
            V1 -= bias[i] * l1[i]
            g1[i] -= Q[i] + bias[i]
            gm[i] = 0.5 * (g0[i] + g1[i])
        corr = 0.0
        nn = dl0 * dl0 + dl1 * dl1 + dl2 * dl2
        if nn > 1e-30:
            corr = (V1 - V0 - (gm[0] * dl0 + gm[1] * dl1 + gm[2] * dl2)) / nn
        dl = (dl0, dl1, dl2)
        for i in range(3):
            mid[i] = 0.5 * (l[i] + l1[i])  # the Newton matrix's column stiffness at the midpoint
        column_stiffness(mid, p, gas, prm, T, kd)
        for i in range(3):
            acc = 0.0
            for j in range(3):
                vj = 2.0 * dl[j] / dt - v[j]
                acc += M[i, j] * (vj - v[j]) + dt * D[i, j] * 0.5 * (vj + v[j])
                A[i, j] = 2.0 * M[i, j] / dt + D[i, j]
            A[i, i] += 0.5 * dt * kd[i]
            R[i] = acc + dt * (gm[i] + corr * dl[i])
        solve3(A, R, delta)
        step = 0.0
        for i in range(3):
            l1[i] -= delta[i]
            step = max(step, abs(delta[i]))
        if step < tol:
            break
    else:
        it = max_iter + 1
    for i in range(3):
        v[i] = 2.0 * (l1[i] - l[i]) / dt - v[i]
        l[i] = l1[i]
    return it


#: the pin's chord Newton: finite-difference step (m) of its Jacobian, the iterations a full solve
#: may take, and the steps a Jacobian serves at most
PIN_H = 1e-7
PIN_ITER = 40
PIN_REUSE = 20
#: the pin's state ``r``: the residual (N) when its Jacobian was computed, the steps left to it, the
#: chambers' mode it was computed in (1 gas, 0 held), the residual of the last step (N)
R_REF, R_LEFT, R_GAS, R_LAST = 0, 1, 2, 3


@njit(cache=True)
def pin(l, p, gas, f_base, prm, T, bod, tool, fkc, tol, max_it, J, r, bias):
    """Eq. 35's equilibrium, and the bias that puts the potential's equilibrium there.

    Chord Newton on :func:`fk_force` ``= 0`` from ``l`` (3,) m, in place, toward the column lengths
    of ``Robot.fk``'s pose at held gauge pressures ``p`` or, with ``gas``, chamber contents ``p``
    (Pa m^3), tool force ``f_base`` (base frame, N): until a step moves no column by ``tol`` (m), at
    most ``max_it`` steps (one, to track a moving equilibrium from step to step). ``J`` (3, 3): the
    chord's Jacobian, in and out (NaN: compute it); ``r`` (4,): its state (``R_*``). A fresh
    Jacobian is computed when there is none, it was computed in the other chambers' mode, it has
    served ``PIN_REUSE`` steps, or the residual is more than twice the one it was computed at or the
    last step's, or did not halve within this call. Then ``bias = grad W(l) - Q_tool(l)`` (3,) N, so
    that ``grad W - Q_tool - bias`` vanishes at ``l``: a constant force for given chambers and load,
    so the biased potential ``W - f . x_tool - bias . l`` stays exactly conservative (docs/model.md
    section 11). Returns the last step (m; NaN if the state is not finite)."""
    Q, Qp, Qm, x, dl, wk = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(12)
    fk_force(l, p, gas, f_base, prm, T, bod, fkc, Q)
    mode = 1.0 if gas else 0.0
    step, last = math.inf, r[R_LAST]
    for it in range(max_it):
        rn = max(abs(Q[0]), abs(Q[1]), abs(Q[2]))
        r[R_LEFT] -= 1.0
        if (not math.isfinite(J[0, 0]) or r[R_GAS] != mode or r[R_LEFT] < 0.0 or rn > 2.0 * r[R_REF] + 1e-9
                or rn > (0.5 if it > 0 else 2.0) * last + 1e-9):
            for j in range(3):
                for i in range(3):
                    x[i] = l[i]
                x[j] = l[j] + PIN_H
                fk_force(x, p, gas, f_base, prm, T, bod, fkc, Qp)
                x[j] = l[j] - PIN_H
                fk_force(x, p, gas, f_base, prm, T, bod, fkc, Qm)
                for i in range(3):
                    J[i, j] = (Qp[i] - Qm[i]) / (2.0 * PIN_H)
            r[R_REF], r[R_LEFT], r[R_GAS] = rn, PIN_REUSE, mode
        last = rn
        solve3(J, Q, dl)
        step = 0.0
        for i in range(3):
            if dl[i] > 0.005:  # a 5 mm cap per step (comparisons keep a NaN)
                dl[i] = 0.005
            elif dl[i] < -0.005:
                dl[i] = -0.005
            a = abs(dl[i])
            if not a <= step:  # NaN too: it stays NaN
                step = a
            l[i] -= dl[i]
        if not step >= tol:
            break
        if it + 1 < max_it:
            fk_force(l, p, gas, f_base, prm, T, bod, fkc, Q)
    r[R_LAST] = last
    potential(l, p, gas, prm, T, bod, bias, wk)
    generalised_force(l, f_base, prm, tool, Q, wk)
    for i in range(3):
        bias[i] -= Q[i]
    return step
