"""Inverse kinematics helpers of :class:`ocm.robot.model.Robot` (eq. 36): the one-segment IK on the
compiled kernels (:mod:`ocm.robot.fast_ik`), the redundant (multi-segment) position IK, and the
nearest reachable point of a refused target.

Conventions as :mod:`ocm.robot.model`: pressures gauge Pa (..., 3K), positions of the tool point
in the world frame (m).
"""

from __future__ import annotations

import math

import numpy as np

from ocm.compiling import kernel_array
from ocm.errors import RangeError
from ocm.robot import fast_ik
from ocm.robot import kinematics as kin
from ocm.robot import statics as st

#: m: a target this close to the reachable set counts as reachable (column lengths clamped to their
#: range by at most this, then the tool point checked by the FK)
REACH_TOL = 1e-6


#: m: a column length clamped to its range by more than this is checked by the FK of the pressures
#: (a smaller clamp moves the tool point by far less than REACH_TOL)
CLAMP_CHECK = 1e-8


def format_mm(dist_m) -> str:
    """A distance (m) as mm with four significant digits (never "0.00 mm" for a refusal)."""
    return f"{dist_m * 1e3:.4g} mm"


def _flat_args(robot, batch, payload_kg, f_ext, m_ext):
    """payload, f_ext, m_ext flattened to the N = prod(batch) targets where they are per target."""
    N = int(np.prod(batch, dtype=int))
    m = robot.config.payload_kg if payload_kg is None else payload_kg
    m = float(m) if np.ndim(m) == 0 else np.broadcast_to(np.asarray(m, float), batch).reshape(N)
    out = [m]
    for v in (f_ext, m_ext):
        if v is None or np.ndim(v) <= 1:
            out.append(v)
        else:
            out.append(np.broadcast_to(np.asarray(v, float), batch + (3,)).reshape(N, 3))
    return out


def _select(args, rows):
    """The per-target arguments of _flat_args (payload (N,), f_ext and m_ext (N, 3)) at the flat indices ``rows``."""
    m, fe, me = args
    return [m[rows] if np.ndim(m) else m] + [v[rows] if v is not None and np.ndim(v) == 2 else v for v in (fe, me)]


def fill_rows(robot, res, rows, P, args, fk=None):
    """Set the IK result ``res`` at the flat target indices ``rows`` to the FK of pressures P (m, 3K)."""
    if fk is None:
        fk = robot.fk(P, *_select(args, rows), saturate=True)
    shape = np.shape(res.reachable)

    def put(a, v, tail):
        a = np.array(a, copy=True).reshape((-1,) + tail)
        a[rows] = v
        return a.reshape(shape + tail)

    K = robot.K
    res.pressures = put(res.pressures, P, (3 * K,))
    res.su = put(res.su, fk.su, (K, 3))
    res.lengths = put(res.lengths, fk.lengths, (K, 3))
    res.position = put(res.position, fk.position, (3,))
    res.quaternion = put(res.quaternion, fk.quaternion, (4,))
    res.forces = [put(f, g, f.shape[len(shape):]) for f, g in zip(res.forces, fk.forces)]
    res.strains = [put(f, g, f.shape[len(shape):]) for f, g in zip(res.strains, fk.strains)]
    res.reachable = put(res.reachable, True, ())
    res.reason = put(res.reason, "", ())


def check_clamped(robot, res, target, clamped, payload_kg, f_ext, m_ext):
    """Targets whose column lengths were clamped to their range (``clamped``, batch bool): reachable if
    the FK of the IK's pressures is within REACH_TOL of the target; the result then holds that FK."""
    batch = np.shape(clamped)
    rows = np.flatnonzero(np.reshape(clamped, -1))
    args = _flat_args(robot, batch, payload_kg, f_ext, m_ext)
    P = np.reshape(res.pressures, (-1, 3 * robot.K))[rows]
    fk = robot.fk(P, *_select(args, rows), saturate=True)
    dist = np.linalg.norm(fk.position - np.reshape(target, (-1, 3))[rows], axis=-1)
    good = dist <= REACH_TOL
    fill_rows(robot, res, rows[good], P[good], args, _Rows(fk, good))
    reachable, reason = np.array(res.reachable).reshape(-1), np.array(res.reason, dtype=object).reshape(-1)
    for r, d in zip(rows[~good], dist[~good]):
        reachable[r] = False
        reason[r] = (f"its column lengths are within {REACH_TOL:g} m of their ranges, but the tool point of those "
                     f"pressures misses it by {format_mm(d)}")
    res.reachable, res.reason = reachable.reshape(batch), reason.reshape(batch)


def pressure_jacobian(robot, fk):
    """Tool-point Jacobian (N, 3, 3K) w.r.t. the pressures (m/Pa) at a batch FK (N,): the implicit
    function theorem on the FK's own Newton Jacobian, ``dz/dP = (I - dG/dz)^-1 dG/dP`` (the OCM bending
    stiffness frozen as in the FK's Newton steps), then the chain Jacobian w.r.t. the lengths."""
    n = 3 * robot.K
    dz = np.linalg.solve(np.eye(n) - fk.jacobian_z, fk.dG_dP)
    Lz = np.zeros((n, n))
    for k in range(robot.K):
        Lz[3 * k:3 * k + 3, 3 * k:3 * k + 3] = robot._Lmat[k]
    Jl = robot.chain_jacobian(fk.lengths)[:, :3]
    return Jl @ (Lz @ dz)


def descend(robot, target, P, args, tol=1e-10, max_iter=80, damping=1e-4, movable=None, least=False):
    """Projected damped least squares on the pressures: from P (N, 3K) toward the tool-point targets
    (N, 3), every iterate inside the regulator range, a step kept only where it brings the point
    closer (else halved). Columns at a bound that the step would push out, columns at a stop (no
    slope) and columns not ``movable`` ((3K,) bool) do not move. ``args``: payload, f_ext, m_ext as
    :func:`_flat_args`. ``least``: after each step the pressures move down to the least that hold the
    configuration reached (``Robot.pressures_for``): a column is then at the onset of its stop, where
    it still has a slope, instead of inside the flat part (for the nearest-point search). Returns
    (P, tool points (N, 3), configurations (N, K, 3), distance (N,) m)."""
    lo, hi = robot.p_min, robot.p_max
    scale = hi - lo
    P = np.array(P, dtype=float)
    fk = robot.fk(P, *args, saturate=True, tol=1e-12)
    pos, su = fk.position.copy(), fk.su.copy()
    err = np.linalg.norm(target - pos, axis=-1)
    trust = np.ones(len(P))
    rows_fk = np.arange(len(P))  # the rows fk holds
    for _ in range(max_iter):
        live = np.flatnonzero((err > tol) & (trust > 1e-6))
        if not len(live):
            break
        sub = _select(args, live)
        if fk is not None and np.isin(live, rows_fk).all():
            fk = _Rows(fk, np.searchsorted(rows_fk, live))
        else:
            fk = robot.fk(P[live], *sub, saturate=True, tol=1e-12)
        e = target[live] - fk.position
        J = pressure_jacobian(robot, fk) * scale
        g = np.einsum("nij,ni->nj", J, e)
        Pl = P[live]
        free = ~(((Pl <= lo) & (g < 0)) | ((Pl >= hi) & (g > 0)))
        if movable is not None:
            free &= movable
        for _pass in range(P.shape[1]):  # active set: a column the step would push past a bound stays
            Jf = J * free[:, None, :]
            A = Jf @ np.swapaxes(Jf, -1, -2) + damping ** 2 * np.eye(3)
            dx = np.einsum("nij,ni->nj", Jf, np.linalg.solve(A, e[..., None])[..., 0])
            dx *= (np.minimum(1.0, 0.1 / np.maximum(np.abs(dx).max(-1), 1e-300)) * trust[live])[:, None]
            cross = free & (((Pl + dx * scale < lo) & (Pl <= lo)) | ((Pl + dx * scale > hi) & (Pl >= hi)))
            if not cross.any():
                break
            free &= ~cross
        Pn = np.clip(Pl + dx * scale, lo, hi)
        fkn = robot.fk(Pn, *sub, saturate=True, tol=1e-12)
        errn = np.linalg.norm(target[live] - fkn.position, axis=-1)
        better = errn < err[live]
        trust[live[better & (err[live] - errn < 1e-10)]] = 0.0  # no real progress: a (local) nearest point
        rows = live[better]
        P[rows], pos[rows], su[rows], err[rows] = Pn[better], fkn.position[better], fkn.su[better], errn[better]
        trust[live] = np.where(better, np.minimum(2 * trust[live], 1.0) * (trust[live] > 0), 0.5 * trust[live])
        fk, rows_fk = (fkn, live) if better.all() else (None, None)
        if least and len(rows):
            sr = _select(args, rows)
            Pq, _, _, okq, _, _ = robot._pressures(su[rows], *sr)
            same = okq & (np.linalg.norm(robot.fk(Pq, *sr, saturate=True).position - pos[rows], axis=-1) < 1e-9)
            P[rows[same]] = Pq[same]
            fk = None
    return P, pos, su, err


def length_range(robot, su, args):
    """(lo, hi), each (N, K, 3) m: every column's length at pressure_min and at pressure_max under
    the column forces of configuration su (N, K, 3) (statics: the forces depend on the configuration
    only), strains clipped at the stops as in the FK: ``l = sum_j (l0 (1 + clip(eps(F_ij, P))) +
    spacer)`` (eq. 34). A column of that configuration is held by a pressure in the regulator range
    exactly where its length lies in [lo, hi] (the length is nondecreasing in P)."""
    m, fe, me = args
    mass = robot._payload(m)
    forces = robot.column_forces(su, mass, fe, me)
    out = np.empty((2,) + su.shape)
    for k, (seg, lut, F) in enumerate(zip(robot.segments, robot.luts, forces)):
        for b, p in enumerate((robot.p_min, robot.p_max)):
            e = np.clip(lut.strain(F, np.full(F.shape, float(p)), clamp=True).value, seg.strain_min, seg.strain_max)
            out[b, :, k] = (seg.l0 * (1.0 + e) + seg.spacer).sum(axis=-2)
    return out[0], out[1]


def descend_lengths(robot, target, su, args, tol=1e-10, max_iter=60, damping=1e-6, step_m=0.01):
    """Projected damped least squares on the column lengths (the configuration) toward the tool-point
    targets (N, 3), from configurations su (N, K, 3): every iterate inside the lengths that pressures
    in the regulator range can hold (:func:`length_range`, recomputed at each iterate: the box moves
    with the loads), a step kept only where it brings the point closer (else halved). Unlike
    :func:`descend` a column at a stop keeps its slope here (its length, not its pressure, is the
    unknown; the stop is a bound of the box), so the flat part of a stop does not hold the descent.
    Returns (su, distance (N,) m)."""
    K = robot.K
    Sm = [seg.su_matrix() for seg in robot.segments]  # eq. 26's inverse, in closed form

    def su_of(L):
        return np.stack([L[:, k] @ Sm[k].T for k in range(K)], axis=1)

    def pos_of(L):
        return robot._chain(L)[:, :3, 3]

    L = robot.lengths_from_su(np.asarray(su, dtype=float))
    lo, hi = length_range(robot, su_of(L), args)
    L = np.clip(L, lo, hi)
    err = np.linalg.norm(target - pos_of(L), axis=-1)
    trust = np.ones(len(L))
    for _ in range(max_iter):
        live = np.flatnonzero((err > tol) & (trust > 1e-8))
        if not len(live):
            break
        sub = _select(args, live)
        Ll = L[live]
        lo, hi = length_range(robot, su_of(Ll), sub)
        Ll = np.clip(Ll, lo, hi)
        e = target[live] - pos_of(Ll)
        err[live] = np.linalg.norm(e, axis=-1)
        J = robot.chain_jacobian(Ll)[:, :3]
        g = np.einsum("nij,ni->nj", J, e).reshape(Ll.shape)
        free = ~(((Ll <= lo) & (g < 0)) | ((Ll >= hi) & (g > 0))).reshape(len(live), -1)
        Jf = J * free[:, None, :]
        A = Jf @ np.swapaxes(Jf, -1, -2) + damping ** 2 * np.eye(3)
        dl = np.einsum("nij,ni->nj", Jf, np.linalg.solve(A, e[..., None])[..., 0])
        dl *= (np.minimum(1.0, step_m / np.maximum(np.abs(dl).max(-1), 1e-300)) * trust[live])[:, None]
        Ln = np.clip(Ll + dl.reshape(Ll.shape), lo, hi)
        errn = np.linalg.norm(target[live] - pos_of(Ln), axis=-1)
        better = errn < err[live]
        L[live] = np.where(better[:, None, None], Ln, Ll)
        err[live] = np.where(better, errn, err[live])
        trust[live] = np.where(better, np.minimum(2 * trust[live], 1.0), 0.5 * trust[live])
    return su_of(L), err


class _Rows:
    """The rows ``sel`` of an FKResult's fields (for :func:`descend` and :func:`fill_rows`)."""

    def __init__(self, fk, sel):
        for name in ("su", "lengths", "position", "quaternion", "jacobian_z", "dG_dP"):
            setattr(self, name, getattr(fk, name)[sel])
        self.forces = [f[sel] for f in fk.forces]
        self.strains = [e[sel] for e in fk.strains]


def ik_redundant(robot, target, payload_kg=None, f_ext=None, m_ext=None, starts=8):
    """Position IK of a robot with several segments (3K > 3 pressures), by :func:`descend`: first
    the base segment's three pressures alone, the others at pressure_min (a square problem: the
    form of the workspace sweep); where that misses, every pressure free from there; where that
    misses too, from each of the ``starts`` nearest points of a 5-level pressure grid (the best
    kept: the descent is local, and a stop's flat region can hold one start). Then the least pressures that
    hold the configuration found (``Robot.pressures_for``), kept where their FK reaches the target
    too. Returns an IKResult; reachable where the tool point is within REACH_TOL of the target."""
    from ocm.robot.model import IKResult

    batch = target.shape[:-1]
    x = target.reshape(-1, 3)
    N, n = len(x), 3 * robot.K
    args = _flat_args(robot, batch, payload_kg, f_ext, m_ext)
    robot.check_hold(np.atleast_1d(args[0]), None if f_ext is None else np.reshape(f_ext, (-1, 3))[:1])
    base_only = np.arange(n) < 3
    P, _, su, err = descend(robot, x, np.full((N, n), robot.p_min), args, movable=base_only)
    miss = np.flatnonzero(err > REACH_TOL)
    if len(miss):  # every column free, from there
        P2, _, su2, err2 = descend(robot, x[miss], P[miss], _select(args, miss))
        P[miss], su[miss], err[miss] = P2, su2, err2
    miss = np.flatnonzero(err > REACH_TOL)
    if len(miss):  # restart from the `starts` nearest points of a pressure grid, keep the best
        grid = pressure_levels(robot, 5)
        fkg = robot.fk(grid, *_select(args, [0]), saturate=True) if np.ndim(args[0]) else robot.fk(
            grid, *args, saturate=True)
        near = np.argsort(((fkg.position[None] - x[miss, None]) ** 2).sum(-1), axis=1)[:, :starts]
        gridded = miss
        rows = np.repeat(miss, near.shape[1])
        P2, _, su2, err2 = descend(robot, x[rows], grid[near.ravel()], _select(args, rows), least=True)
        pick = np.argmin(err2.reshape(near.shape), axis=1) + np.arange(len(miss)) * near.shape[1]
        P2, su2, err2 = P2[pick], su2[pick], err2[pick]
        better = err2 < err[miss]
        P[miss[better]], su[miss[better]], err[miss[better]] = P2[better], su2[better], err2[better]
        miss = np.flatnonzero(err > REACH_TOL)
    if len(miss):  # on the column lengths, from the best so far and from the grid points
        starts_su = np.concatenate([su[miss, None], fkg.su[near[np.searchsorted(gridded, miss)]]], axis=1)
        m = starts_su.shape[1]
        rows = np.repeat(miss, m)
        sub = _select(args, rows)
        su2, err2 = descend_lengths(robot, x[rows], starts_su.reshape(-1, robot.K, 3), sub)
        pick = np.argmin(err2.reshape(len(miss), m), axis=1) + np.arange(len(miss)) * m
        sub = _select(args, rows[pick])
        P2 = np.clip(robot._pressures(su2[pick], *sub)[0], robot.p_min, robot.p_max)
        # the box's lower ends move with the loads (a column at pressure_min): the pressures finish it
        P2, _, su2, err2 = descend(robot, x[miss], P2, sub, least=True)
        better = err2 < err[miss]
        P[miss[better]], su[miss[better]], err[miss[better]] = P2[better], su2[better], err2[better]
    Pl, _, _, okl, _, _ = robot._pressures(su, *args)
    fkl = robot.fk(np.clip(Pl, robot.p_min, robot.p_max), *args, saturate=True)
    errl = np.linalg.norm(x - fkl.position, axis=-1)
    use = okl & (errl <= np.maximum(err, REACH_TOL))
    fk = robot.fk(P, *args, saturate=True) if not use.all() else fkl
    res = IKResult(pressures=P, lengths=fk.lengths, su=fk.su, position=fk.position, quaternion=fk.quaternion,
                   forces=fk.forces, strains=fk.strains, reachable=np.ones(N, dtype=bool),
                   reason=np.full(N, "", dtype=object))
    fill_rows(robot, res, np.flatnonzero(use), Pl[use], args, _Rows(fkl, use))
    dist = np.where(use, errl, err)
    ok = dist <= REACH_TOL
    reason = np.array(res.reason, dtype=object)
    for r in np.flatnonzero(~ok):
        reason[r] = (f"the pressures within the regulator range come no closer than {format_mm(dist[r])} "
                     f"(damped least squares from pressure_min_Pa = {robot.p_min:g} Pa)")
    b = (lambda a: a[0]) if not batch else (lambda a: a.reshape(batch + a.shape[1:]))
    return IKResult(pressures=b(res.pressures), lengths=b(res.lengths), su=b(res.su), position=b(res.position),
                    quaternion=b(res.quaternion), forces=[b(f) for f in res.forces],
                    strains=[b(e) for e in res.strains], reachable=b(ok), reason=b(reason))


def pressure_levels(robot, levels):
    """Every combination (levels^3K, 3K) of ``levels`` equally spaced pressures over the regulator range (Pa)."""
    n = 3 * robot.K
    axis = np.linspace(robot.p_min, robot.p_max, levels)
    return np.stack(np.meshgrid(*([axis] * n), indexing="ij"), -1).reshape(-1, n)


def nearest_reachable(robot, target, payload_kg=None, f_ext=None, m_ext=None, levels=None, starts=8):
    """(pressures (3K,), tool point (3,)): the reachable tool point nearest ``target`` (3,) (world, m).

    The FK of a pressure grid (``levels`` per actuator: 17 for one segment, 5 for more) gives the
    ``starts`` nearest grid points; :func:`descend` from each (projected damped least squares on
    the distance, inside the regulator range); the closest result is returned with the least
    pressures that hold its configuration."""
    target = np.asarray(target, dtype=float).reshape(3)
    grid = pressure_levels(robot, levels or (17 if robot.K == 1 else 5))
    one = [None if v is None else np.asarray(v, float).reshape(-1)[:3] for v in (f_ext, m_ext)]  # one target's
    args = [float(np.ravel(robot.config.payload_kg if payload_kg is None else payload_kg)[0])] + one
    fk = robot.fk(grid, *args, saturate=True)
    best = np.argsort(np.linalg.norm(fk.position - target, axis=-1))[:starts]
    P, pos, su, err = descend(robot, np.broadcast_to(target, (len(best), 3)), grid[best], args, max_iter=60,
                              least=True)
    i = int(np.argmin(err))
    least, _, _, ok, _, _ = robot._pressures(su[i], *args)  # the least pressures of that configuration
    if ok and np.linalg.norm(robot.fk(least, *args, saturate=True).position - pos[i]) < 1e-9:
        return least, pos[i]
    return P[i], pos[i]


def ik_pose(robot, position, quaternion=None, payload_kg=None, f_ext=None, m_ext=None, p0=None, damping=1e-4,
            tol=1e-9, max_iter=100, orientation_weight=0.05):
    """``Robot.ik_pose``: damped least squares on the pressures toward a tool position and tip quaternion."""
    position = st.check_shapes("position", position, (3,)).reshape(3)
    n = 3 * robot.K
    P = np.full(n, robot.p_min + 0.02 * (robot.p_max - robot.p_min)) if p0 is None else \
        np.asarray(p0, dtype=float).reshape(n).copy()
    scale = robot.p_max - robot.p_min
    for _ in range(max_iter):
        fk = robot.fk(P, payload_kg, f_ext, m_ext, saturate=True, tol=1e-12)
        e = position - fk.position
        if quaternion is not None:
            qe = kin.quaternion_multiply(quaternion, kin.quaternion_conjugate(fk.quaternion))
            qe = qe if qe[0] >= 0 else -qe
            rot = 2.0 * qe[1:] * (np.arctan2(np.linalg.norm(qe[1:]), qe[0]) / max(np.linalg.norm(qe[1:]), 1e-300)) \
                if np.linalg.norm(qe[1:]) > 0 else np.zeros(3)
            err = np.concatenate([e, orientation_weight * rot])
        else:
            err = e
        if np.linalg.norm(err) < tol:
            return P, fk
        J = robot.jacobian(P, payload_kg, f_ext, m_ext, fk=fk) * scale  # per unit of the range
        A = J[:3] if quaternion is None else np.concatenate([J[:3], orientation_weight * J[3:]])
        free = ~(((P <= robot.p_min) & ((A.T @ err) < 0)) | ((P >= robot.p_max) & ((A.T @ err) > 0)))
        Af = A[:, free]
        dx = Af.T @ np.linalg.solve(Af @ Af.T + damping ** 2 * np.eye(len(Af)), err)
        dx = dx / max(1.0, np.abs(dx).max() / 0.1)
        P[free] = np.clip(P[free] + dx * scale, robot.p_min, robot.p_max)
    raise RangeError(f"pose target {np.round(position, 6).tolist()} m not reached within the regulator range "
                     f"after {max_iter} steps: closest tool point {np.round(fk.position, 6).tolist()} m "
                     f"({np.linalg.norm(e) * 1e3:.3f} mm away) at pressures {np.round(P, 1).tolist()} Pa")


def ik(robot, target, payload_kg=None, f_ext=None, m_ext=None, strict=True, nearest=True):
    """``Robot.ik`` (its docstring): the one-segment closed form (compiled), several segments
    by :func:`ik_redundant`; the clamped targets checked by the FK; strict: the nearest point."""
    from ocm.robot.model import IKResult, batched

    a = np.asarray(target, dtype=float)  # (one reduction for finiteness: check_shapes is slow on one target)
    target = a if a.shape[-1:] == (3,) and math.isfinite(a.sum()) else st.check_shapes("target", target, (3,))
    if robot.K != 1:
        res = ik_redundant(robot, target, payload_kg, f_ext, m_ext)
    else:
        batch = target.shape[:-1]
        held, mass = robot._held_mass(payload_kg, batch)
        fe, me = robot._external("f_ext", f_ext, batch, False), robot._external("m_ext", m_ext, batch, False)
        robot.check_hold(held, None if f_ext is None else fe)
        x = kernel_array(target.reshape(-1, 3))
        su, lengths, P, forces, strains, position, quaternion, info, value, gap, bad = fast_ik.ik_run(
            x, mass, fe, me, robot._rest, robot._sg, robot._fr, *robot._tables, robot.base, robot._has_tool,
            float(robot.p_min), float(robot.p_max), 1e-12, REACH_TOL, 100)
        ok, reason = reasons(robot, info, value, batch, bad)
        b = batched(batch)
        res = IKResult(pressures=b(P), lengths=b(lengths), su=b(su), position=b(position),
                       quaternion=b(quaternion), forces=[b(forces)], strains=[b(strains)], reachable=ok,
                       reason=reason, target=target)
        if not bad and gap.max(initial=0.0) <= CLAMP_CHECK:  # every target reached exactly
            return res
        clamped = np.asarray(ok) & (b(gap) > CLAMP_CHECK)
        if clamped.any():
            check_clamped(robot, res, target, clamped, payload_kg, f_ext, m_ext)
    if strict and not np.all(res.reachable):
        batch = np.shape(res.reachable)
        args = _flat_args(robot, batch, payload_kg, f_ext, m_ext)
        for r in np.flatnonzero(~np.reshape(res.reachable, -1)):
            t = target.reshape(-1, 3)[r]
            why = np.reshape(res.reason, -1)[r]
            if not nearest:
                raise RangeError(f"target {np.round(t, 6).tolist()} m is outside the workspace: {why}")
            q, pt = robot.nearest_reachable(t, *_select(args, [r]))
            dist = float(np.linalg.norm(pt - t))
            if dist <= REACH_TOL:  # within the tolerance of the reachable set: reachable
                fill_rows(robot, res, [r], q[None], args)
                continue
            raise RangeError(f"target {np.round(t, 6).tolist()} m is outside the workspace: {why}; "
                             f"nearest reachable point {np.round(pt, 6).tolist()} m ({format_mm(dist)} "
                             f"away) at pressures {np.round(q, 1).tolist()} Pa")
    res.target = target
    return res


def reason_text(robot, code, k, i=0, j=0, value=0.0):
    """Why a configuration is not reachable, from the codes of fast_ik.pressures_point."""
    if code in (1, 2):
        side = "below pressure_min_Pa" if code == 1 else "above pressure_max_Pa"
        return (f"segment {k + 1} column {i + 1} would need a pressure {side} (the robot file's range "
                f"{robot.p_min:g}..{robot.p_max:g} Pa)")
    if code == 3:
        seg = robot.segments[k]
        return (f"segment {k + 1} column {i + 1} would need a mean strain of {value:.4g} per floor, beyond "
                f"the stops [{seg.strain_min:g}, {seg.strain_max:g}] of its OCMs")
    return f"segment {k + 1}: pressure solve did not converge (residual {value:.3g} m)"


def reasons(robot, info, value, batch, bad):
    """(ok, reason) arrays of batch shape from the kernels' failure codes (info[:, 4]: no arc)."""
    if not bad:
        if not batch:
            return np.array(True), np.array("", dtype=object)
        return np.ones(batch, dtype=bool), np.full(batch, "", dtype=object)
    ok = (info[:, 0] == 0) & (info[:, 4] == 0)
    reason = np.full(len(ok), "", dtype=object)
    for n in np.flatnonzero(~ok):
        reason[n] = ("no constant-curvature arc of the segment reaches it" if info[n, 4] else
                     reason_text(robot, *(int(v) for v in info[n, :4]), float(value[n])))
    return ok.reshape(batch), reason.reshape(batch)
