"""The numpy reference (oracle) of the manipulator model, for the tests: an independent implementation
of the equations the compiled production path (:mod:`ocm.robot.fast`, :mod:`ocm.robot.fast_ik`) solves.

* the OCM maps (eqs. 24, 25, 33) from the LUT's public query methods on arrays (``strain``,
  ``dstrain``, ``force``, ``moment``, ``pressure``; their table evaluation is checked against an
  independent numpy one in test_lut_kernels.py), not from the robot kernels' inlined calls;
* the column forces (eqs. 27-31) by numpy arrays on the floor loads of
  :func:`ocm.robot.statics.floor_loads` (the load geometry is checked against a brute-force
  placement of every body in test_robot.py);
* FK (eq. 35): Newton on the same fixed-point map, vectorised over the batch, with its Jacobian
  assembled from the loads' derivatives; ``jacobian`` also with the passive terms' central differences;
* IK (eq. 36): the least pressure per column by a vectorised safeguarded Newton on the bracket.

Nothing in ``src`` imports this; tests compare :class:`ocm.robot.model.Robot` against it. The
geometry that is not the subject (frames, packed constants, pressure checks) is the production
robot's (attribute access falls through to it).
"""

from __future__ import annotations

import functools
import warnings

import numpy as np

from ocm.errors import ConvergenceError
from ocm.lut import LUTGrid, build_lut
from ocm.robot import fast
from ocm.robot import inverse as inv
from ocm.robot import kinematics as kin
from ocm.robot import statics as st
from ocm.robot.model import FKResult, IKResult

FD_STEP = 1e-7  # m and rad: central-difference step of the passive terms in the exact Jacobian
PRESSURE_TOL = 1e-7  # Pa: width of the bracket at which the least-pressure search stops
REACH_TOL = 1e-6  # m: as ocm.robot.inverse.REACH_TOL

#: a coarse LUT grid (built in about a second): the comparisons are between two implementations on the
#: same tables, and the physics properties hold on any smooth tables
COARSE = LUTGrid(n_strain=33, pressure_step_Pa=10e3, n_force=33, n_bend_strain=9, n_bend_angle=9,
                 bend_pressure_step_Pa=20e3, n_bend_moment=9)


@functools.lru_cache(maxsize=4)
def coarse_lut(design):
    """The ActuatorLUT of ``design`` on the COARSE grid (cached per session)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the coarse grid trips the accuracy self-check
        return build_lut(design, COARSE, progress=False)


class OCMMaps:
    """The three OCM maps the robot needs, from an ``ActuatorLUT`` (eqs. 24, 25, 33).

    ``strain(F, P)`` -> eps, d eps/dF, d eps/dP, inside; ``backbone(eps)`` -> F_A(eps, 0);
    ``stiffness(psi, s)`` -> F_B(psi, s)/psi (N m/rad), smooth at psi = 0.
    """

    def __init__(self, lut):
        self.lut = lut
        self.design = lut.design

    def strain(self, F, P):
        q = self.lut.strain(F, P, clamp=True)
        try:
            eF, eP = self.lut.dstrain(F, P, clamp=True).value
        except TypeError:  # a LUT whose dstrain has no clamp flag
            eF, eP = self.lut.dstrain(F, P).value
        inside = np.asarray(q.inside, dtype=bool)
        eF = np.where(inside, eF, 0.0)
        eP = np.where(inside, eP, 0.0)
        return np.asarray(q.value, dtype=float), eF, eP, inside

    def backbone(self, eps):
        return np.asarray(self.lut.force(eps, 0.0, clamp=True).value, dtype=float)

    def stiffness(self, psi, s):
        psi = np.maximum(psi, fast.PSI_MIN)
        return np.asarray(self.lut.moment(psi, s, 0.0, clamp=True).value, dtype=float) / psi


class Reference:
    """The numpy reference of a production :class:`ocm.robot.model.Robot` (same config and LUTs)."""

    def __init__(self, robot):
        self.robot = robot
        self.maps = [OCMMaps(lut) for lut in robot.luts]
        self._Bsu = [seg.su_matrix() for seg in robot.segments]

    def __getattr__(self, name):
        return getattr(self.robot, name)

    def _loads(self, su, mass, f_ext=None, m_ext=None, jac=False):
        sus = [tuple(su[..., k, c] for c in range(3)) for k in range(self.K)]
        return st.floor_loads(self.segments, sus, self.base, self.gravity, self.tool_offset, mass, f_ext, m_ext, jac)

    def passive(self, su):
        """Per segment (F_bb, dF_bb/dS, kb) at configuration su (..., K, 3): the backbone OCM's force
        ``F_A(eps_b, 0)`` (N) at backbone strain ``eps_b = (S/F - spacer)/l0 - 1``, its derivative
        w.r.t. S (N/m), and ``kb = sum F_B(theta/F, s_c)/(theta/F)`` (N m/rad) over the bending OCMs,
        each at its own length ``s_c`` per floor."""
        out = []
        for k, seg in enumerate(self.segments):
            S, ux, uy = su[..., k, 0], su[..., k, 1], su[..., k, 2]
            F = seg.floors
            maps = self.maps[k]
            s_bb = S / F - seg.spacer
            if seg.backbone:
                e_bb = s_bb / seg.l0 - 1.0
                fbb = maps.backbone(e_bb)
                eF = maps.strain(fbb, np.zeros_like(fbb))[1]
                dfbb = np.where(eF != 0, 1.0 / np.where(eF != 0, eF, 1.0), 0.0) / (F * seg.l0)
            else:
                fbb = dfbb = np.zeros_like(S)
            psi = np.hypot(ux, uy) / F
            l_cols = (su[..., k, :] @ self._Lmat[k].T) / F - seg.spacer
            s_all = np.concatenate([l_cols, s_bb[..., None]], axis=-1) if seg.backbone else l_cols
            kb = maps.stiffness(psi[..., None], s_all).sum(-1)
            out.append((fbb, dfbb, kb))
        return out

    def column_forces(self, su, mass, f_ext=None, m_ext=None):
        """Column forces per segment, each (..., F, 3) (N), at configuration su (..., K, 3).

        Floor loads (statics.floor_loads) minus the backbone's axial force and the bent OCMs'
        moment ``M_ocm = -kb psi w_hat = -(kb/F) (-uy, ux)``, shared by eq. 29 (statics.share).
        """
        loads = self._loads(su, mass, f_ext, m_ext)
        return self._share(su, loads, self.passive(su)), loads

    def _share(self, su, loads, passive):
        out = []
        for k, seg in enumerate(self.segments):
            ux, uy = su[..., k, 1], su[..., k, 2]
            fbb, _, kb = passive[k]
            mx = loads.M[k][..., 0] + (kb * uy / seg.floors)[..., None]
            my = loads.M[k][..., 1] - (kb * ux / seg.floors)[..., None]
            out.append(st.share(loads.Fz[k] - fbb[..., None], mx, my, seg.d, seg.gamma1))
        return out

    def _strains(self, k, F, P):
        """Clipped strains, d eps/dF, d eps/dP, saturated mask for segment k; F (..., F, 3), P (..., 3)."""
        seg = self.segments[k]
        e, eF, eP, inside = self.maps[k].strain(F, P[..., None, :])
        hi, lo = e > seg.strain_max, e < seg.strain_min
        sat = hi | lo | ~inside
        e = np.clip(e, seg.strain_min, seg.strain_max)
        eF = np.where(hi | lo, 0.0, eF)
        eP = np.where(hi | lo, 0.0, eP)
        return e, eF, eP, sat

    def _G(self, z, P, mass, f_ext, m_ext, jac=True, exact=False):
        """G(z): configuration from the strains under the loads at z (numpy path). z (N, K, 3), P (N, K, 3).

        ``jac``: also dG/dz and dG/dP. The load geometry's derivatives are exact (statics.point_loads);
        the LUT's passive terms enter as in the compiled Newton (backbone force linear in S with its
        exact stiffness, kb frozen) or, ``exact``, by central differences of ``passive`` (step FD_STEP).
        """
        N, K = z.shape[0], self.K
        n = 3 * K
        loads = self._loads(z, mass, f_ext, m_ext, jac=jac)
        passive = self.passive(z)
        forces = self._share(z, loads, passive)
        if jac and exact:
            steps = np.eye(n).reshape(n, K, 3) * FD_STEP
            zz = np.concatenate([z[:, None] + steps, z[:, None] - steps], axis=1)  # (N, 2n, K, 3)
            dpas = [tuple((v[:, :n] - v[:, n:]) / (2 * FD_STEP) for v in p) for p in self.passive(zz)]
        Gz = np.empty((N, K, 3))
        dG = np.empty((N, n, n)) if jac else None
        dGP = np.zeros((N, n, n)) if jac else None
        strains, sat = [], np.zeros(N, dtype=bool)
        for k, seg in enumerate(self.segments):
            Fk = forces[k]
            e, eF, eP, s = self._strains(k, Fk, P[:, k, :])
            sat |= s.any(axis=(-1, -2))
            l = (seg.l0 * (1.0 + e) + seg.spacer).sum(axis=-2)  # (N, 3)
            Gz[:, k] = l @ self._Bsu[k].T
            if jac:
                fbb, dfbb, kb = passive[k]
                dA = loads.dFz[k].copy()  # (N, F, n)
                dMx, dMy = loads.dM[k][..., 0, :].copy(), loads.dM[k][..., 1, :].copy()
                if exact:
                    dfbb_z, _, dkb_z = dpas[k]  # (N, n)
                    ux, uy = z[:, k, 1], z[:, k, 2]
                    dA -= dfbb_z[:, None, :]
                    dMx += (dkb_z * uy[:, None])[:, None, :] / seg.floors
                    dMy -= (dkb_z * ux[:, None])[:, None, :] / seg.floors
                else:
                    dA[..., 3 * k] -= dfbb[:, None]
                dMx[..., 3 * k + 2] += (kb / seg.floors)[:, None]
                dMy[..., 3 * k + 1] -= (kb / seg.floors)[:, None]
                dF = st.share(dA, dMx, dMy, seg.d, seg.gamma1)  # (N, F, n, 3)
                dl = seg.l0 * (eF[:, :, None, :] * dF).sum(axis=1)  # (N, n, 3): d l_i / d z_m
                dG[:, 3 * k:3 * k + 3, :] = np.swapaxes(dl @ self._Bsu[k].T, -1, -2)
                dlP = seg.l0 * eP.sum(axis=-2)  # (N, 3): d l_i / d P_i
                dGP[:, 3 * k:3 * k + 3, 3 * k:3 * k + 3] = self._Bsu[k][None] * dlP[:, None, :]
            strains.append(e)
        return Gz, dG, dGP, forces, strains, sat

    def check_hold(self, payload_kg, f_ext=None):
        """Flags (n, K, 2) and largest column force (n, K) of the straight robot at rest under payloads
        (n,): an OCM beyond strain_max at pressure_min / below strain_min at pressure_max."""
        worst = np.atleast_1d(np.asarray(payload_kg, dtype=float))
        mass = worst + self.config.tool_mass_kg
        fe = None if f_ext is None else np.asarray(f_ext, dtype=float).reshape(-1, 3)[:1]
        z = np.broadcast_to(self._rest, (len(worst), self.K, 3))
        forces, _ = self.column_forces(z, mass, fe)
        flags = np.zeros((len(worst), self.K, 2), dtype=bool)
        fmax = np.zeros((len(worst), self.K))
        for k, seg in enumerate(self.segments):
            F = forces[k]  # (n, F, 3)
            eps_lo = self.maps[k].strain(F, np.full(F.shape, self.p_min))[0]
            eps_hi = self.maps[k].strain(F, np.full(F.shape, self.p_max))[0]
            flags[:, k, 0] = (eps_lo > seg.strain_max).any(axis=(1, 2))
            flags[:, k, 1] = (eps_hi < seg.strain_min).any(axis=(1, 2))
            fmax[:, k] = F.max(axis=(1, 2))
        return flags, fmax

    def fk(self, pressures, payload_kg=None, f_ext=None, m_ext=None, saturate=False, tol=1e-9, max_iter=40,
           z0=None) -> FKResult:
        """FK (eq. 35) as ``Robot.fk``: Newton on the whole batch (stopping on its largest step); no
        payload check (:meth:`check_hold`)."""
        P = self.check_pressures(pressures)
        batch = P.shape[:-1]
        Pf = P.reshape(-1, self.K, 3)
        N = Pf.shape[0]
        mass = np.broadcast_to(self._payload(payload_kg), batch).reshape(N)
        def per_point(name, v):
            return None if v is None else np.broadcast_to(st.check_shapes(name, v, (3,)), batch + (3,)).reshape(N, 3)

        fe, me = per_point("f_ext", f_ext), per_point("m_ext", m_ext)
        z = np.broadcast_to(self._rest if z0 is None else np.asarray(z0, float), (N, self.K, 3)).copy()
        if z0 is None:  # predictor: one fixed-point step from the straight rest configuration
            z = self._G(z, Pf, mass, fe, me, jac=False)[0]
        step_max = np.array(fast.STEP_MAX * self.K)
        dl = np.inf
        for it in range(1, max_iter + 1):  # noqa: B007 (it: the iterations, reported after the loop)
            Gz, dG, dGP, F0s, strains, sat = self._G(z, Pf, mass, fe, me, jac=True)
            r = (Gz - z).reshape(N, -1)
            J = dG - np.eye(3 * self.K)
            dz = -np.linalg.solve(J, r[..., None])[..., 0]
            scale = np.max(np.abs(dz) / step_max, axis=-1, keepdims=True)
            dz = dz / np.maximum(scale, 1.0)
            dz = dz.reshape(N, self.K, 3)
            z = z + dz
            dl = float(np.max(np.abs(self.lengths_from_su(dz)))) if N else 0.0
            if dl < tol:
                break
        else:
            raise ConvergenceError(f"FK: Newton did not converge in {max_iter} iterations: last step moved a "
                                   f"column by {dl:.3g} m (tolerance {tol:.3g} m)")
        # final evaluation at the solution (forces and strains consistent with z)
        Gz, dG, dGP, F0s, strains, sat = self._G(z, Pf, mass, fe, me, jac=True)
        if not saturate and sat.any():
            self._raise_saturated(Pf, F0s, sat)
        lengths = self.lengths_from_su(z)
        T = self._chain(lengths)
        return FKResult(
            pressures=P, lengths=lengths.reshape(batch + (self.K, 3)), su=z.reshape(batch + (self.K, 3)),
            transform=T.reshape(batch + (4, 4)), position=T[:, :3, 3].reshape(batch + (3,)),
            quaternion=kin.rotation_to_quaternion(T[:, :3, :3]).reshape(batch + (4,)),
            forces=[f.reshape(batch + f.shape[1:]) for f in F0s],
            strains=[e.reshape(batch + e.shape[1:]) for e in strains],
            saturated=sat.reshape(batch), iterations=it, step=dl,
            jacobian_z=dG.reshape(batch + dG.shape[1:]), dG_dP=dGP.reshape(batch + dGP.shape[1:]),
        )

    def jacobian(self, pressures, payload_kg=None, f_ext=None, m_ext=None):
        """Pose Jacobian (6, 3K) w.r.t. the pressures of one query (``Robot.jacobian``, exact): the implicit
        function theorem on this map's dG/dz with the passive terms by central differences."""
        fk = self.fk(pressures, payload_kg, f_ext, m_ext, saturate=True)
        n = 3 * self.K
        z, P = fk.su.reshape(1, self.K, 3), fk.pressures.reshape(1, self.K, 3)
        mass = np.reshape(self._payload(payload_kg), 1)
        fe = None if f_ext is None else np.reshape(f_ext, (1, 3))
        me = None if m_ext is None else np.reshape(m_ext, (1, 3))
        _, dG, dGP, *_ = self._G(z, P, mass, fe, me, jac=True, exact=True)
        dz = np.linalg.solve(np.eye(n) - dG, dGP)
        Lz = np.zeros((n, n))
        for k in range(self.K):
            Lz[3 * k:3 * k + 3, 3 * k:3 * k + 3] = self._Lmat[k]
        return (self.chain_jacobian(self.lengths_from_su(z)) @ (Lz @ dz))[0]

    def pressures_for(self, su, payload_kg=None, f_ext=None, m_ext=None, tol=1e-12, max_iter=100):
        """(P, forces, strains, ok, reason, largest clamp) of configurations su (..., K, 3) (``Robot._pressures``)."""
        su = np.asarray(su, dtype=float)
        return pressures_numpy(self, su.reshape(-1, self.K, 3), su.shape[:-2], payload_kg, f_ext, m_ext, tol,
                               max_iter)

    def ik(self, target, payload_kg=None, f_ext=None, m_ext=None):
        """One-segment IK (eq. 36) of tool targets (..., 3): the closed-form configuration (the production
        ``su_for_position``), then :meth:`pressures_for`. Returns an IKResult (no nearest point)."""
        target = np.asarray(target, dtype=float)
        su, ok_geo = self.robot.su_for_position(target)
        safe = np.where(ok_geo[..., None, None], su, self._rest)
        P, forces, strains, ok, reason, _ = self.pressures_for(safe, payload_kg, f_ext, m_ext)
        reason = np.where(ok_geo, reason, "no constant-curvature arc of the segment reaches it")
        lengths = self.lengths_from_su(safe)
        T = self._chain(np.maximum(lengths.reshape(-1, self.K, 3), 1e-9)).reshape(lengths.shape[:-2] + (4, 4))
        return IKResult(pressures=P, lengths=lengths, su=safe, position=T[..., :3, 3],
                        quaternion=kin.rotation_to_quaternion(T[..., :3, :3]), forces=forces, strains=strains,
                        reachable=np.asarray(ok & ok_geo), reason=np.asarray(reason), target=target)


def column_lengths(seg, maps, F, P):
    """Column lengths (N, 3) at pressures P (N, 3) under floor forces F (N, floors, 3), strains clipped
    at the stops (eq. 34): (length, d length/dP, every floor at a stop, strains)."""
    e, _, eP, _ = maps.strain(F, P[:, None, :])
    at = (e >= seg.strain_max) | (e <= seg.strain_min)
    e = np.clip(e, seg.strain_min, seg.strain_max)
    eP = np.where(at, 0.0, eP)
    return (seg.l0 * (1.0 + e) + seg.spacer).sum(-2), seg.l0 * eP.sum(-2), at.all(-2), e


def least_pressures(seg, maps, F, target, P0, pmin, pmax, tol=1e-12, reach=REACH_TOL, max_iter=100):
    """Per column the least pressure in [pmin, pmax] giving length ``target`` (N, 3) (m) under floor
    forces F (N, floors, 3): the numpy form of :func:`ocm.robot.fast_ik.least_pressure`, same algorithm.

    Returns P, code, gap, residual (N, 3) and the strains (N, floors, 3); codes 0 reached (gap: how
    far the target length was clamped to the column's range), 1/2 below pressure_min / above
    pressure_max, 3/-3 beyond a stop (too short / too long with every floor at its stop), 4 not converged.
    """
    N = target.shape[0]
    lo, dlo, stop_lo, _ = column_lengths(seg, maps, F, np.full((N, 3), pmin))
    hi, _, stop_hi, _ = column_lengths(seg, maps, F, np.full((N, 3), pmax))
    r_lo, r_hi = lo - target, hi - target
    P = np.full((N, 3), pmin)
    code = np.zeros((N, 3), dtype=np.int64)
    gap = np.zeros((N, 3))
    resid = r_lo.copy()
    at_min = r_lo >= -tol
    gap[at_min] = np.where(r_lo[at_min] <= tol, 0.0, r_lo[at_min])
    code[at_min & (r_lo > reach)] = np.where(stop_lo, -3, 1)[at_min & (r_lo > reach)]
    short = ~at_min & (r_hi < -tol)
    fail_hi = short & (-r_hi > reach)
    P[fail_hi], gap[fail_hi], resid[fail_hi] = pmax, -r_hi[fail_hi], r_hi[fail_hi]
    code[fail_hi] = np.where(stop_hi, 3, 2)[fail_hi]
    shift = np.where(short & ~fail_hi, -r_hi, 0.0)
    gap = np.where(short & ~fail_hi, shift, gap)
    goal = target - shift
    done = at_min | fail_hi
    a, ra, dra = np.full((N, 3), pmin), lo - goal, dlo
    b = np.full((N, 3), pmax)
    x = np.clip(P0, pmin, pmax)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(max_iter):
            if done.all():
                break
            length, dr, _, _ = column_lengths(seg, maps, F, x)
            r = length - goal
            live = ~done
            below = live & (r < -tol)
            a, ra, dra = np.where(below, x, a), np.where(below, r, ra), np.where(below, dr, dra)
            b = np.where(live & ~below, x, b)
            conv = live & ~below & (r <= tol) & (dr > 0)
            P[conv], resid[conv] = x[conv], r[conv]
            done |= conv
            narrow = ~done & (b - a <= PRESSURE_TOL)
            P[narrow] = b[narrow]
            done |= narrow
            nxt = np.where(dr > 0, x - r / dr, np.nan)
            bad = ~((a < nxt) & (nxt < b))
            nxt = np.where(bad, np.where(dra > 0, a - ra / dra, np.nan), nxt)
            bad2 = bad & (~((a < nxt) & (nxt < b)) | (nxt == x))
            x = np.where(done, x, np.where(bad2, 0.5 * (a + b), nxt))
    P[~done], code[~done] = x[~done], 4
    length, _, _, strains = column_lengths(seg, maps, F, P)
    resid = np.where(code == 0, length - goal, resid)
    return P, code, gap, resid, strains



def pressures_numpy(robot, z, batch, payload_kg, f_ext, m_ext, tol, max_iter):
    """``Robot._pressures`` in numpy: configurations z (N, K, 3) of batch shape
    ``batch``; returns (P, forces, strains, ok, reason, largest clamp (m)) as ``Robot._pressures``."""
    N = z.shape[0]
    mass = np.broadcast_to(robot._payload(payload_kg), batch).reshape(N)
    fe = None if f_ext is None else np.broadcast_to(np.asarray(f_ext, float), batch + (3,)).reshape(N, 3)
    me = None if m_ext is None else np.broadcast_to(np.asarray(m_ext, float), batch + (3,)).reshape(N, 3)
    lengths = robot.lengths_from_su(z)
    forces, _ = robot.column_forces(z, mass, fe, me)
    P = np.empty((N, robot.K, 3))
    strains, ok, reason = [], np.ones(N, dtype=bool), np.full(N, "", dtype=object)
    gap_max = np.zeros(N)
    for k, seg in enumerate(robot.segments):
        F = forces[k]  # (N, F, 3)
        target = lengths[:, k]  # (N, 3)
        # start: the pressure that gives every floor the column's mean strain at its mean force
        e_mean = (target / seg.floors - seg.spacer) / seg.l0 - 1.0
        p0 = np.asarray(robot.maps[k].lut.pressure(F.mean(axis=-2), e_mean, clamp=True).value, dtype=float)
        P[:, k], code, gap, resid, e = least_pressures(seg, robot.maps[k], F, target, p0, robot.p_min,
                                                       robot.p_max, tol, REACH_TOL, max_iter)
        strains.append(e)
        gap_max = np.maximum(gap_max, np.where(code == 0, gap, 0.0).max(-1))
        for n in np.flatnonzero(ok & (code != 0).any(-1)):
            i = int(np.argmax(code[n] != 0))
            c = abs(int(code[n, i]))
            reason[n] = inv.reason_text(robot, c, k, i, 0, e_mean[n, i] if c == 3 else resid[n, i])
        ok &= ~(code != 0).any(-1)
    return (P.reshape(batch + (3 * robot.K,)), [f.reshape(batch + f.shape[1:]) for f in forces],
            [e.reshape(batch + e.shape[1:]) for e in strains], ok.reshape(batch), reason.reshape(batch),
            gap_max.reshape(batch))


