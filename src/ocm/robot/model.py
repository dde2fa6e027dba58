"""The OCM manipulator: forward (eq. 35) and inverse (eq. 36) kinematics from pressures with loads.

Conventions are those of :mod:`ocm.robot.kinematics` (frames, ``gamma_i``, bending angle theta,
bending direction phi, ``u = theta (cos phi, sin phi)``) and :mod:`ocm.robot.statics` (floor
loads, column forces push positive). Pressures are gauge Pa, three per segment, base segment
first: ``(..., 3 K)``. Positions are of the tool point in the world frame (m), quaternions scalar
first ``(w, x, y, z)`` of the tip orientation in the world frame.

FK (eq. 35): the loads depend on the configuration, so the coupled problem
``z = G(z, P)`` with ``z = (S, ux, uy)`` per segment is solved by Newton's method:
``G`` = loads at z -> column forces (eqs. 27-31) -> strains ``eps = F_A^-1(F, P)`` (eq. 33,
the LUT) -> column lengths (eq. 34) -> z (eq. 26). The Jacobian ``dG/dz`` is the chain of the
LUT's exact ``d eps/dF`` and the exact derivative of the force map (analytic load geometry,
backbone force linear in S, OCM bending stiffness frozen per step); Newton stops when the last
step moves no column by more than ``tol`` (default 1e-9 m). Strain limits act as hard stops
(``saturate=True``) or raise RangeError (default).

IK (eq. 36, :mod:`ocm.robot.inverse`): the target fixes the configuration (closed form for one
segment; damped least squares on the pressures for more), the statics there give the column forces,
and each column gets the least pressure that gives its length (strains clipped at the stops).

Every solve runs compiled (:mod:`ocm.robot.fast`, :mod:`ocm.robot.fast_ik`, in parts on ocm's thread
pool for large batches) on the LUT's tables (``ActuatorLUT`` with bending tables; anything else is refused).
The tests check it against an independent numpy reference of the same equations
(``tests/robot_oracle.py``) and against physics it must obey.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ocm.compiling import kernel_array
from ocm.errors import ConvergenceError, DesignError, RangeError
from ocm.robot import fast, fast_ik
from ocm.robot import inverse as inv
from ocm.robot import kinematics as kin
from ocm.robot import statics as st
from ocm.robot.config import RobotConfig, load_robot


@dataclass
class FKResult:
    """Equilibrium configuration for a batch of pressures (batch shape ``B``)."""

    pressures: np.ndarray  # B + (3K,) Pa
    lengths: np.ndarray  # B + (K, 3) column lengths (m)
    su: np.ndarray  # B + (K, 3) (S, ux, uy) per segment (m, rad, rad)
    transform: np.ndarray  # B + (4, 4) world pose of the tool frame
    position: np.ndarray  # B + (3,) tool point, world (m)
    quaternion: np.ndarray  # B + (4,) tip orientation, world, (w, x, y, z)
    forces: list  # per segment B + (F, 3) column forces (N), push positive
    strains: list  # per segment B + (F, 3) OCM strains
    saturated: np.ndarray  # B bool: some OCM at a strain limit (hard stop)
    iterations: int  # Newton iterations (the most any point of the batch needed)
    step: float  # largest column-length change of the last Newton step (m)
    jacobian_z: np.ndarray | None = field(repr=False, default=None)  # B + (3K, 3K) dG/dz at the solution
    dG_dP: np.ndarray | None = field(repr=False, default=None)  # B + (3K, 3K) dG/dP at the solution

    @property
    def config(self):
        """(S, theta, phi) per segment, each B + (K,)."""
        S, ux, uy = np.moveaxis(self.su, -1, 0)
        theta = np.hypot(ux, uy)
        return S, theta, np.where(theta == 0, 0.0, np.arctan2(uy, ux))


@dataclass
class IKResult:
    pressures: np.ndarray  # B + (3K,) Pa
    lengths: np.ndarray  # B + (K, 3) m
    su: np.ndarray  # B + (K, 3)
    position: np.ndarray  # B + (3,) the tool point of that configuration (m)
    quaternion: np.ndarray  # B + (4,)
    forces: list
    strains: list
    reachable: np.ndarray  # B bool
    reason: np.ndarray  # B object: '' or why not reachable
    target: np.ndarray | None = None  # B + (3,) the targets asked for (m)

    @property
    def clamp_distance(self) -> np.ndarray:
        """B (m): how far the reached tool point is from the target. Above 1e-9 m the target was off the
        reachable set (by at most ``inverse.REACH_TOL``) and was clamped to it."""
        return np.linalg.norm(self.position - self.target, axis=-1)

    @property
    def clamped(self) -> np.ndarray:
        """B bool: the target was clamped to the reachable set (``clamp_distance`` > 1e-9 m)."""
        return self.clamp_distance > 1e-9


def batched(batch):
    """Reshape (N, ...) kernel outputs to batch + (...) (an index for a single query)."""
    if not batch:
        return lambda a: a[0]
    return lambda a: a.reshape(batch + a.shape[1:])


def _distinct(values):
    """The distinct values of a 1-D array, ascending (``np.unique`` without its numpy.ma import: the
    single CLI query does not load it)."""
    s = np.sort(values)
    return s[np.concatenate(([True], s[1:] != s[:-1]))]


class Robot:
    """A manipulator model: a :class:`RobotConfig` and one OCM LUT per segment design.

    ``config``: a config, a built-in name or a robot TOML file (default ``paper``). ``lut`` (required:
    the tables are a choice, never built behind the caller's back): an ``ActuatorLUT`` (``ocm.load_lut``,
    ``ocm.build_lut``) for robots of one design, or a callable design -> LUT, such as ``ocm.default_lut``
    (the project's table of each segment's design, cached on disk, built once per machine).
    """

    def __init__(self, config: RobotConfig | str | None = None, lut=None):
        if lut is None:
            raise TypeError("Robot(config, lut=...): the LUT is required. Pass lut=ocm.default_lut (the cached "
                            "default table of each segment's design, built once per machine), "
                            "lut=ocm.load_lut(path) or lut=ocm.build_lut(design)")
        self.config = config if isinstance(config, RobotConfig) else load_robot(config)
        cfg = self.config
        self.K = cfg.n_segments
        self.segments = [
            st.SegmentStatics(d=s.d_m, gamma1=s.gamma1_rad, floors=s.floors, l0=des.l0_m, spacer=s.spacer_m,
                              ocm_mass=des.mass_kg, plate_mass=s.plate_mass_kg, backbone=s.backbone,
                              strain_min=des.strain_min, strain_max=des.strain_max)
            for s, des in zip(cfg.segments, cfg.designs)
        ]
        tables = {}
        self.luts = []  # one LUT per segment (segments of one design share it)
        for des in cfg.designs:
            if des.digest not in tables:
                if callable(lut) and not hasattr(lut, "strain"):
                    table = lut(des)
                else:
                    table = lut
                    if getattr(table, "design", des).digest != des.digest:
                        raise DesignError(f"the LUT is for design {table.design.name!r}, the robot's segment "
                                          f"uses {des.name!r}: pass a LUT per design (a callable design -> LUT)")
                if not fast.usable(table):
                    raise DesignError(f"the LUT for design {des.name!r} ({type(table).__name__}) cannot be used: the "
                                      f"robot model needs an ocm.lut.ActuatorLUT with bending tables (build_lut, "
                                      f"load_lut or default_lut)")
                tables[des.digest] = table
            self.luts.append(tables[des.digest])
        self.base = cfg.base_transform
        self.gravity = np.asarray(cfg.gravity_m_per_s2, dtype=float)
        self.tool_offset = np.asarray(cfg.tool_offset_m, dtype=float)
        self.tool = np.eye(4)
        self.tool[:3, 3] = self.tool_offset
        self.p_min, self.p_max = cfg.pressure_min_Pa, cfg.pressure_max_Pa
        self._Lmat = [seg.lengths_matrix() for seg in self.segments]
        # (kernel inputs below stay writable: a read-only array is another numba type, another compilation;
        # nothing writes them)
        self._rest = np.array([[seg.floors * (seg.l0 + seg.spacer), 0.0, 0.0] for seg in self.segments])
        self._rest1 = self._rest.reshape(1, self.K, 3)
        self._none3 = np.zeros((1, 3))  # f_ext / m_ext absent
        self._tool_mass: dict[float, np.ndarray] = {}  # payload -> (1,) tool + payload, for the kernels
        # packed constants of the compiled kernels: geometry and frames, the LUTs' tables
        self._sg = st.segment_array(self.segments)
        self._fr = st.frame_array(self.base, self.gravity, self.tool_offset)
        self._has_tool = bool(np.any(self.tool_offset != 0))
        luts = list({id(t): t for t in self.luts}.values())
        self._sg[:, st.SG_LUT] = [next(i for i, t in enumerate(luts) if t is lut) for lut in self.luts]
        self._tables = fast.pack_luts(luts)  # (B, LM)

    # ------------------------------------------------------------------ helpers
    @property
    def rest_su(self) -> np.ndarray:
        """(K, 3): every OCM at its rest length, straight."""
        return self._rest.copy()

    def _payload(self, payload_kg):
        m = self.config.payload_kg if payload_kg is None else payload_kg
        m = np.asarray(m, dtype=float)
        if not np.all(np.isfinite(m)) or np.any(m < 0):
            raise RangeError(f"payload_kg = {m!r} is not allowed: must be finite and >= 0 kg")
        return m + self.config.tool_mass_kg

    def _mass1(self, mass):
        """(1,) array of a tool + payload mass (kg), remembered: a single query's inputs should cost nothing."""
        a = self._tool_mass.get(mass)
        if a is None:
            if len(self._tool_mass) > 64:
                self._tool_mass.clear()
            a = self._tool_mass[mass] = np.array([mass])
        return a

    def _payload_scalar(self, payload_kg):
        """(payload, tool + payload) as floats for a scalar payload (fast path), else None."""
        if payload_kg is None:
            m = float(self.config.payload_kg)
        elif isinstance(payload_kg, (float, int)) and not isinstance(payload_kg, bool):
            m = float(payload_kg)
        else:
            return None
        if not (0.0 <= m < np.inf):
            self._payload(m)  # raises the error
        return m, m + self.config.tool_mass_kg

    def check_pressures(self, pressures) -> np.ndarray:
        """Pressures as an array (..., 3K) inside the regulator range, else RangeError naming it."""
        P = np.asarray(pressures, dtype=float)
        n = 3 * self.K
        if P.ndim == 0 or P.shape[-1] != n:
            raise RangeError(f"pressures have shape {P.shape}: expected (..., {n}) "
                             f"(three per segment, Pa, base segment first)")
        bad = ~np.isfinite(P) | (P < self.p_min) | (P > self.p_max)
        if bad.any():
            *point, j = (int(i) for i in np.argwhere(bad)[0])
            where = f"segment {j // 3 + 1} column {j % 3 + 1}" + (f" of point {point}" if point else "")
            raise RangeError(f"pressure {float(P[(*point, j)]):g} Pa of {where} is outside the regulator range "
                             f"[{self.p_min:g}, {self.p_max:g}] Pa (the robot's pressure_min_Pa, pressure_max_Pa)")
        return P

    def lengths_from_su(self, su):
        """Column lengths (..., K, 3) from (S, ux, uy) per segment (..., K, 3) (eq. 26)."""
        return np.stack([su[..., k, :] @ self._Lmat[k].T for k in range(self.K)], axis=-2)

    def column_forces(self, su, mass, f_ext=None, m_ext=None):
        """Column forces per segment, each (..., F, 3) (N, push positive), at configuration su (..., K, 3)
        under the tool + payload ``mass`` (kg, scalar or (...,)) and the world f_ext (N), m_ext (N m).

        Floor loads (statics.point_loads) minus the backbone's axial force ``F_A(eps_b, 0)`` and the
        bent OCMs' moment ``M_ocm = -(kb/F) (-uy, ux)``, ``kb = sum F_B(theta/F, s_c)/(theta/F)``,
        shared by eq. 29 (compiled: fast.forces_batch).
        """
        su = np.asarray(su, dtype=float)
        batch = su.shape[:-2]
        m = kernel_array(mass, batch).reshape(-1)
        fe, me = self._external("f_ext", f_ext, batch), self._external("m_ext", m_ext, batch)
        forces = fast.forces_batch(kernel_array(su.reshape(-1, self.K, 3)), m, fe, me, self._sg, self._fr,
                                   *self._tables)
        return [forces[:, k, :s.floors].reshape(batch + (s.floors, 3)) for k, s in enumerate(self.segments)]

    def _external(self, name, value, batch, check=True):
        """External force/moment as ((1 or N), 3) world rows for the kernels (zeros for None): always a
        :func:`~ocm.compiling.kernel_array`, so that the kernels have one compiled signature whether or
        not the caller's array is read-only (a broadcast view)."""
        if value is None:
            return self._none3
        a = st.check_shapes(name, value, (3,)) if check else np.asarray(value, dtype=float)
        if a.ndim == 1:
            return kernel_array(a.reshape(1, 3))
        return kernel_array(a, batch + (3,)).reshape(-1, 3)

    # ------------------------------------------------------------------ FK (eq. 35)
    def fk(self, pressures, payload_kg=None, f_ext=None, m_ext=None, saturate=False, tol=1e-9,
           max_iter=40, z0=None) -> FKResult:
        """Equilibrium tip pose for pressures (..., 3K) Pa under gravity, payload and external loads.

        ``payload_kg`` (scalar or batch, default the config's) hangs at the tool point with the tool
        mass; ``f_ext`` (N) at the tool point and ``m_ext`` (N m), world frame, (3,) or batch.
        ``saturate``: strain limits as hard stops (reported in ``saturated``) instead of RangeError.
        ``z0``: start of the Newton iteration ((K, 3) or batch + (K, 3)); default one fixed-point step
        from the straight rest configuration. Compiled (:mod:`ocm.robot.fast`, in parts on ocm's thread pool
        for large batches).
        """
        P = np.asarray(pressures, dtype=float)
        n = 3 * self.K
        if P.ndim == 0 or P.shape[-1] != n:
            self.check_pressures(P)
        batch = P.shape[:-1]
        Pf = P.reshape(-1, n)
        N = Pf.shape[0]
        try:  # the argument checks, pressures first
            pm = self._payload_scalar(payload_kg)
            if pm is None:
                mass = kernel_array(self._payload(payload_kg), batch).reshape(-1)
                held = mass - self.config.tool_mass_kg
            else:
                held, mass = pm[0], self._mass1(pm[1])
            fe = self._external("f_ext", f_ext, batch)
            me = self._external("m_ext", m_ext, batch)
        except RangeError:
            self.check_pressures(P)
            raise
        if z0 is None:
            zs = self._rest1
        else:
            zs = np.asarray(z0, dtype=float)
            zs = kernel_array(zs.reshape(1, self.K, 3)) if zs.ndim == 2 else kernel_array(zs, (N, self.K, 3))
        B, LM = self._tables
        zl, FS, J2, T, quat, sat, code, iters, step, fail, anysat = fast.fk_run(
            kernel_array(Pf), mass, fe, me, zs, z0 is None, float(tol), int(max_iter), self._sg, self._fr,
            B, LM, self.base, float(self.p_min), float(self.p_max))
        if code == 1:
            self.check_pressures(P)
        self.check_hold(held, None if f_ext is None else fe)
        if code == 2:
            raise ConvergenceError(f"FK: Newton did not converge in {max_iter} iterations: last step moved a "
                                   f"column by {fail:.3g} m (tolerance {tol:.3g} m)")
        if code == 3:
            self._chain(zl[:, 1])  # a column length <= 0: kinematics names it
        if not saturate and anysat:
            forces = [FS[:, 0, k, :s.floors] for k, s in enumerate(self.segments)]
            self._raise_saturated(Pf.reshape(N, self.K, 3), forces, sat)
        it = int(iters) if N else 1
        if not batch:  # one query: plain indexing (each reshape costs about as much as a Newton step)
            return FKResult(
                pressures=P, lengths=zl[0, 1], su=zl[0, 0], transform=T[0], position=T[0, :3, 3], quaternion=quat[0],
                forces=[FS[0, 0, k, :s.floors] for k, s in enumerate(self.segments)],
                strains=[FS[0, 1, k, :s.floors] for k, s in enumerate(self.segments)], saturated=sat.reshape(()),
                iterations=it, step=float(step), jacobian_z=J2[0, 0], dG_dP=J2[0, 1])
        b = batched(batch)
        return FKResult(
            pressures=P, lengths=b(zl[:, 1]), su=b(zl[:, 0]), transform=b(T), position=b(T[:, :3, 3]),
            quaternion=b(quat), forces=[b(FS[:, 0, k, :s.floors]) for k, s in enumerate(self.segments)],
            strains=[b(FS[:, 1, k, :s.floors]) for k, s in enumerate(self.segments)], saturated=b(sat),
            iterations=it, step=float(step), jacobian_z=b(J2[:, 0]), dG_dP=b(J2[:, 1]))

    def chain_jacobian(self, lengths):
        """``kinematics.chain_jacobian`` (..., 6, 3K) of this robot (world frame) at column lengths (..., K, 3)."""
        return kin.chain_jacobian([lengths[..., k, :] for k in range(self.K)], [s.d for s in self.segments],
                                  [s.gamma1 for s in self.segments], base=self.base, tool=self.tool)

    def _chain(self, lengths):
        return kin.chain_transform([lengths[:, k] for k in range(self.K)], [s.d for s in self.segments],
                                   [s.gamma1 for s in self.segments], base=self.base, tool=self.tool)

    def _raise_saturated(self, Pf, F0s, sat):
        n = int(np.argmax(sat))
        for k, seg in enumerate(self.segments):
            q = self.luts[k].strain(F0s[k][n], Pf[n, k][None, :], clamp=True)
            raw, inside = np.asarray(q.value, dtype=float), np.asarray(q.inside, dtype=bool)
            bad = (raw > seg.strain_max) | (raw < seg.strain_min) | ~inside
            if bad.any():
                j, i = (int(v) for v in np.argwhere(bad)[0])
                where = f" at batch index {n}" if len(Pf) > 1 else ""
                value = f"{raw[j, i]:.4g}" if inside[j, i] else "beyond the LUT"
                raise RangeError(
                    f"pressures {Pf[n].ravel().tolist()} Pa{where}: segment {k + 1} column {i + 1} floor {j + 1} "
                    f"would reach strain {value} under {F0s[k][n][j, i]:.4g} N, outside the operating range "
                    f"[{seg.strain_min:g}, {seg.strain_max:g}] of design {self.config.designs[k].name!r}",
                    remedy=("saturate", "use saturate=True to treat the limits as hard stops"))

    # ------------------------------------------------------------------ holding a payload
    def check_hold(self, payload_kg, f_ext=None):
        """RangeError if the straight robot cannot hold ``payload_kg`` within the strain limits at any
        pressure of the regulator range (the most loaded floor, nearest the base)."""
        if f_ext is None:  # the answer depends on the payload only: remember the ones that passed
            cache = self.__dict__.setdefault("_held", set())
            if isinstance(payload_kg, float) and payload_kg in cache:
                return
            m = np.atleast_1d(np.asarray(payload_kg, dtype=float)).ravel()
            worst = np.array([v for v in _distinct(m) if float(v) not in cache])
            if len(worst) == 0:
                return
            self._check_hold(worst, None)
            cache.update(float(v) for v in worst)
            return
        m = np.atleast_1d(np.asarray(payload_kg, dtype=float)).ravel()
        self._check_hold(_distinct(m), f_ext)

    def _check_hold(self, worst, f_ext):
        mass = worst + self.config.tool_mass_kg
        fe = None if f_ext is None else kernel_array(np.asarray(f_ext, float).reshape(-1, 3)[:1])
        flags, fmax = fast.hold_batch(mass, self._none3 if fe is None else fe, self._rest, self._sg, self._fr,
                                      *self._tables, float(self.p_min), float(self.p_max))
        for k, seg in enumerate(self.segments):
            bad = flags[:, k].any(-1)
            if bad.any():
                n = int(np.argmax(bad))
                side = (f"stretches an OCM beyond strain {seg.strain_max:g} even at pressure_min_Pa = "
                        f"{self.p_min:g} Pa" if flags[n, k, 0] else
                        f"compresses an OCM below strain {seg.strain_min:g} even at pressure_max_Pa = "
                        f"{self.p_max:g} Pa")
                pull = "tension" if flags[n, k, 0] else "compression"
                raise RangeError(f"payload {worst[n]:g} kg is beyond what robot {self.config.name!r} can hold: "
                                 f"segment {k + 1}'s load (up to {abs(fmax[n, k]):.3g} N of {pull} per column) "
                                 f"{side}")

    # ------------------------------------------------------------------ Jacobian w.r.t. pressures
    def jacobian(self, pressures, payload_kg=None, f_ext=None, m_ext=None, exact=True, fk=None):
        """Jacobian (..., 6, 3K) of the tool pose w.r.t. the pressures (m/Pa, rad/Pa), world frame.

        Rows 0-2: tool-point velocity, rows 3-5: angular velocity (as kinematics.chain_jacobian).
        ``exact=True``: the static equilibrium's derivative by the implicit function theorem,
        ``dz/dP = (I - dG/dz)^-1 dG/dP`` (load redistribution as the robot moves included; dG/dz
        exact in the load geometry, central differences of the LUT's backbone force and bending
        stiffness). ``exact=False``: ``dl/dP`` at fixed forces.
        """
        if fk is None:
            fk = self.fk(pressures, payload_kg, f_ext, m_ext, saturate=True)
        batch = fk.pressures.shape[:-1]
        N, n = int(np.prod(batch, dtype=int)), 3 * self.K
        z = kernel_array(fk.su.reshape(N, self.K, 3))
        _, mass = self._held_mass(payload_kg, batch)
        fe, me = self._external("f_ext", f_ext, batch), self._external("m_ext", m_ext, batch)
        J = fast.jacobian_batch(z, kernel_array(fk.pressures.reshape(N, n)), mass, fe, me, self._sg, self._fr,
                                *self._tables)
        dG, dGP = J[:, 0], J[:, 1]
        dz = np.linalg.solve(np.eye(n) - dG, dGP) if exact else dGP
        # lengths from z (block diagonal), then the chain Jacobian w.r.t. lengths
        Lz = np.zeros((n, n))
        for k in range(self.K):
            Lz[3 * k:3 * k + 3, 3 * k:3 * k + 3] = self._Lmat[k]
        Jl = self.chain_jacobian(self.lengths_from_su(z))
        return (Jl @ (Lz @ dz)).reshape(batch + (6, n))

    # ------------------------------------------------------------------ IK (eq. 36)
    def pressures_for(self, su, payload_kg=None, f_ext=None, m_ext=None, tol=1e-12, max_iter=100, at_stops=False):
        """Pressures (..., 3K) that hold configuration ``su`` (..., K, 3) under the loads (eq. 36).

        Returns (P, forces, strains, ok, reason): the statics at the known configuration give the
        column forces; each column's pressure is the **least** pressure in the regulator range with
        ``sum_j l0 (1 + eps(F_ij, P)) + F spacer = l_i``, strains clipped at the stops as in the FK
        (the length is nondecreasing in P and flat where every floor is at a stop: the solutions
        form an interval, its lower end is returned). A column length beyond its range by at most
        ``inverse.REACH_TOL`` is clamped to it. ``ok`` is False where a column would need a pressure
        outside the regulator range or a strain beyond a stop, and, unless ``at_stops``, where an OCM
        would sit at a stop (the controllers' contract: every OCM inside its operating range; the IK
        allows the stops).
        """
        P, forces, strains, ok, reason, _ = self._pressures(su, payload_kg, f_ext, m_ext, tol, max_iter)
        if not at_stops:
            ok, reason = np.array(ok, copy=True), np.array(reason, dtype=object, copy=True)
            for k, seg in enumerate(self.segments):
                e = np.asarray(strains[k])
                stop = ((e >= seg.strain_max) | (e <= seg.strain_min)).any(axis=(-1, -2)) & ok
                for n in zip(*np.nonzero(stop)) if stop.ndim else ([()] if stop else []):
                    j, i = (int(v) for v in np.argwhere((e[n] >= seg.strain_max) | (e[n] <= seg.strain_min))[0])
                    reason[n] = (f"segment {k + 1} column {i + 1} floor {j + 1} would sit at its strain stop "
                                 f"({float(e[n][j, i]):g}; at_stops=True allows it)")
                ok = ok & ~stop
        return P, forces, strains, ok, reason

    def _pressures(self, su, payload_kg=None, f_ext=None, m_ext=None, tol=1e-12, max_iter=100):
        """:meth:`pressures_for` and the largest column-length clamp per configuration (m)."""
        su = np.asarray(su, dtype=float)
        batch = su.shape[:-2]
        z = su.reshape(-1, self.K, 3)
        held, mass = self._held_mass(payload_kg, batch)
        fe, me = self._external("f_ext", f_ext, batch, False), self._external("m_ext", m_ext, batch, False)
        self.check_hold(held, None if f_ext is None else fe)
        P, FS, info, value, gap, bad = fast_ik.pressures_batch(
            kernel_array(z), mass, fe, me, self._sg, self._fr, *self._tables, float(self.p_min),
            float(self.p_max), float(tol), inv.REACH_TOL, int(max_iter))
        ok, reason = inv.reasons(self, info, value, batch, bad)
        return (P.reshape(batch + (3 * self.K,)),
                [FS[0, :, k, :s.floors].reshape(batch + (s.floors, 3)) for k, s in enumerate(self.segments)],
                [FS[1, :, k, :s.floors].reshape(batch + (s.floors, 3)) for k, s in enumerate(self.segments)],
                ok, reason, gap.reshape(batch))

    def _held_mass(self, payload_kg, batch):
        """(payload for check_hold, tool + payload as (1 or N,) for the kernels)."""
        pm = self._payload_scalar(payload_kg)
        if pm is not None:
            return pm[0], self._mass1(pm[1])
        mass = kernel_array(self._payload(payload_kg), batch).reshape(-1)
        return mass - self.config.tool_mass_kg, mass

    def su_for_position(self, target):
        """Configuration (..., 1, 3) of a one-segment robot whose tool point is at ``target`` (..., 3) (world, m).

        Closed form without a tool offset: in the base frame, ``phi = atan2(y, x)``, ``theta = 2
        atan2(r, z)``, ``S = |p| (theta/2)/sin(theta/2)``; with a tool offset, Newton from that.
        Returns (su, ok) (compiled: fast_ik.su_point).
        """
        if self.K != 1:
            raise RangeError(f"su_for_position: the robot has {self.K} segments; position IK is closed form for one "
                             f"segment only (use ik_pose or pressures_for with a configuration per segment)")
        target = np.asarray(target, dtype=float)
        batch = target.shape[:-1]
        su, ok = fast_ik.su_batch(kernel_array(target.reshape(-1, 3)), self._sg, self._fr, self.base,
                               self._has_tool)
        return su.reshape(batch + (1, 3)), ok.reshape(batch)

    def ik(self, target, payload_kg=None, f_ext=None, m_ext=None, strict=True, nearest=True) -> IKResult:
        """Pressures (..., 3K) that put the tool point at ``target`` (..., 3), world (m) (eq. 36).

        One segment: the closed-form configuration, then per column the least pressure that holds
        it (:meth:`pressures_for`). Several segments: damped least squares on the pressures
        (:func:`ocm.robot.inverse.ik_redundant`), then the least pressures of the configuration found.
        A target within ``inverse.REACH_TOL`` (1e-6 m) of the reachable set is reachable: where a
        column length had to be clamped to its range the FK of the pressures decides.
        ``strict``: an unreachable target raises RangeError naming the nearest reachable point
        (:meth:`nearest_reachable`, only on that path); otherwise the result's
        ``reachable``/``reason`` say which targets failed.
        """
        return inv.ik(self, target, payload_kg, f_ext, m_ext, strict, nearest)

    def ik_config(self, S, theta, phi, payload_kg=None, f_ext=None, m_ext=None, strict=True) -> IKResult:
        """IKResult for a target configuration per segment: S, theta, phi each (..., K) (m, rad, rad) (eq. 36).

        The least pressures that hold it (:meth:`pressures_for`) and the tool pose of the configuration;
        ``strict``: a configuration that cannot be held raises RangeError, otherwise ``reachable`` and
        ``reason`` say which."""
        S, theta, phi = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (S, theta, phi)))
        if S.shape[-1:] != (self.K,):
            raise RangeError(f"S, theta, phi must have shape (..., {self.K}) (one per segment); got {S.shape}")
        if np.any(theta < 0) or np.any(S <= 0) or not np.all(np.isfinite(S + theta + phi)):
            raise RangeError("configuration: need S > 0 m, theta >= 0 rad, all finite")
        su = np.stack([S, theta * np.cos(phi), theta * np.sin(phi)], axis=-1)
        lengths = self.lengths_from_su(su)
        if np.any(lengths <= 0):
            raise RangeError("configuration: some column length S - theta d cos(gamma_i - phi) is <= 0")
        P, forces, strains, ok, reason = self.pressures_for(su, payload_kg, f_ext, m_ext)
        if strict and not np.all(ok):
            n = tuple(int(i) for i in np.argwhere(~np.asarray(ok))[0]) if np.ndim(ok) else ()
            raise RangeError(f"configuration {np.round(su[n], 6).tolist()} (S, ux, uy per segment) is not reachable: "
                             f"{np.asarray(reason)[n]}")
        T = self._chain(lengths.reshape(-1, self.K, 3)).reshape(su.shape[:-2] + (4, 4))
        position = T[..., :3, 3]
        return IKResult(pressures=P, lengths=lengths, su=su, position=position,
                        quaternion=kin.rotation_to_quaternion(T[..., :3, :3]), forces=forces, strains=strains,
                        reachable=ok, reason=reason, target=position)

    def ik_pose(self, position, quaternion=None, payload_kg=None, f_ext=None, m_ext=None, p0=None,
                damping=1e-4, tol=1e-9, max_iter=100, orientation_weight=0.05) -> IKResult:
        """Multi-segment IK: damped least squares on the pressures with the pressure Jacobian.

        Target tool ``position`` (3,) world (m) and optionally the tip ``quaternion`` (w, x, y, z)
        (orientation errors weighted by ``orientation_weight`` m/rad). Each step solves
        ``(A^T A + lambda^2 I) dP = A^T e`` with ``A = W J_P`` (``jacobian``, exact statics) and clips
        the pressures to the regulator range, so the answer is always admissible. Starts from ``p0``
        (default: 2 % of the range above pressure_min, inside the strain limits). Returns the IKResult of
        the pressures found (their FK's configuration and pose); RangeError if the pose is not reached
        to ``tol`` (m, and tol/orientation_weight rad).
        """
        P, fk = inv.ik_pose(self, position, quaternion, payload_kg, f_ext, m_ext, p0, damping, tol, max_iter,
                            orientation_weight)
        return IKResult(pressures=P, lengths=fk.lengths, su=fk.su, position=fk.position, quaternion=fk.quaternion,
                        forces=fk.forces, strains=fk.strains, reachable=np.array(True),
                        reason=np.array("", dtype=object), target=np.asarray(position, dtype=float).reshape(3))

    def nearest_reachable(self, target, payload_kg=None, f_ext=None, m_ext=None):
        """(pressures, point): the reachable tool point nearest ``target`` (3,), world (m)
        (:func:`ocm.robot.inverse.nearest_reachable`: a pressure grid, then projected damped least
        squares from its nearest points; for error messages)."""
        return inv.nearest_reachable(self, target, payload_kg, f_ext, m_ext)
