"""The dynamic model of a one-segment OCM manipulator (docs/model.md section 11).

``M l'' + D l' + grad W(l; chambers) = Q_tool(t) + bias`` in the three column lengths ``l`` (m): a
Lagrangian model, exactly conservative without damping, whose static equilibria are the FK's
(eq. 35) by a constant bias force (:func:`ocm.dynamics.kernels.pin`, ``statics="fk"``, the
default) or the bare potential's (``statics="potential"``, ``bias = 0``):

* ``M`` (3, 3): the kinetic energy of the statics' point masses (each floor's OCMs at its centre,
  the plates, tool and payload at the tool point; :mod:`ocm.robot.statics`) on the
  constant-curvature arc, ``M = B^T (sum_b m_b J_b^T J_b) B`` with ``J_b = dx_b/dz`` taken at the
  straight state at rest length (a constant mass matrix: no Coriolis terms);
* ``W``: the potential of :func:`ocm.dynamics.kernels.potential` from the OCM maps
  (:mod:`ocm.dynamics.maps`), gravity in the base frame (any base orientation);
* ``D``: a viscous dashpot per column (``column_damping_Ns_per_m``);
* ``Q_tool``: a force at the tool point (the loads of a :class:`ocm.twin.LoadSchedule`).

* ``bias``: ``grad W - Q_tool`` at eq. 35's equilibrium for the present chambers and tool load
  (eq. 35's floor-by-floor force, :func:`ocm.dynamics.kernels.fk_force`, is not a gradient, so it
  fixes only where the model rests; the motion about it is the potential's).

The chambers are either held at gauge pressures (``gas=False``: an ideal pressure source) or
closed volumes of isothermal air with content ``c = P_abs V`` (``gas=True``), whose pressure
follows the volume the columns' OCMs enclose (:mod:`ocm.dynamics.pneumatics` fills them).
:meth:`DynamicModel.static` gives the equilibrium, :meth:`DynamicModel.modes` the
small-oscillation frequencies (eigenvalues of ``M^-1 K``, ``K = d^2 W/dl^2``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ocm.dynamics import kernels as kn
from ocm.dynamics.maps import AxialMaps, axial_maps
from ocm.dynamics.pneumatics import PneumaticParams
from ocm.dynamics.pneumatics import advance as pn_advance
from ocm.errors import DesignError
from ocm.robot import statics as st

#: atmospheric pressure (Pa): gauge pressures are against it
P_ATM = 101_325.0
#: the statics of the model: the potential pinned to eq. 35's floor-by-floor equilibria (the
#: FK's), or the bare potential's virtual work with uniform floors (both exactly conservative)
STATICS = ("fk", "potential")


@dataclass(frozen=True)
class DynamicsParams:
    """Mechanical parameters of the dynamic model (SI).

    ``column_damping_Ns_per_m``: viscous damping of each column's OCM film; ``stop_stiffness_N_per_m``:
    the strain stops (tether and end caps) as stiff one-sided springs; ``dt_s``: the integration
    step; ``tol_m``: Newton tolerance of a step; ``dead_volume_m3``: tube and fitting volume added
    to each channel's chambers; ``statics``: one of :data:`STATICS`, where the model rests
    (``fk``: eq. 35's equilibria, :func:`ocm.dynamics.kernels.pin`; ``potential``: ``grad W = Q``)."""

    column_damping_Ns_per_m: float = 3.0
    stop_stiffness_N_per_m: float = 5e4
    dt_s: float = 1e-3
    tol_m: float = 1e-10
    max_iter: int = 50
    dead_volume_m3: float = 8e-6
    statics: str = "fk"


    def __post_init__(self):
        for name in ("stop_stiffness_N_per_m", "dt_s", "tol_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise DesignError(f"dynamics: {name} = {v!r} must be a finite number > 0")
        for name in ("column_damping_Ns_per_m", "dead_volume_m3"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise DesignError(f"dynamics: {name} = {v!r} must be a finite number >= 0")
        if not (1 <= self.max_iter <= 1000):
            raise DesignError(f"dynamics: max_iter = {self.max_iter!r} must be in 1..1000")
        if self.statics not in STATICS:
            raise DesignError(f"dynamics: statics = {self.statics!r} must be one of {', '.join(STATICS)}")


class DynamicModel:
    """The model of the module docstring for the one segment of ``model``
    (:class:`ocm.robot.segment.RobotModel`).

    ``payload_kg``: mass at the tool point besides the tool; ``area_gain``, ``l0_scale`` (3,): per
    column factors on the OCMs' pressure area and rest length (a twin's manufacturing spread);
    ``maps``: the OCM maps (default from the model's LUT)."""

    def __init__(self, model, params: DynamicsParams | None = None, payload_kg: float = 0.0,
                 area_gain=(1.0, 1.0, 1.0), l0_scale=(1.0, 1.0, 1.0), maps: AxialMaps | None = None):
        self.model = model
        self.params = pr = params or DynamicsParams()
        self.maps = mp = maps or axial_maps(model.lut)
        seg = model.segment
        self.floors = F = int(seg.floors)
        self.B = seg.su_matrix()
        prm = np.zeros(kn.P_SIZE)
        prm[kn.P_F], prm[kn.P_L0], prm[kn.P_SPACER] = F, seg.l0, seg.spacer
        prm[kn.P_BACKBONE] = float(seg.backbone)
        prm[kn.P_KBEND] = seg.n_bending * mp.bend_stiffness / F
        prm[kn.P_KSTOP] = pr.stop_stiffness_N_per_m
        prm[kn.P_EMIN], prm[kn.P_EMAX] = seg.strain_min, seg.strain_max
        prm[kn.P_B:kn.P_B + 9] = self.B.ravel()
        R = np.asarray(model.base, dtype=float)[:3, :3]
        prm[kn.P_G:kn.P_G + 3] = R.T @ np.asarray(model.gravity, dtype=float)
        prm[kn.P_SCALE:kn.P_SCALE + 3] = np.asarray(l0_scale, dtype=float)
        prm[kn.P_GAIN:kn.P_GAIN + 3] = np.asarray(area_gain, dtype=float)
        prm[kn.P_VREST], prm[kn.P_VDEAD], prm[kn.P_PATM] = mp.rest_volume, pr.dead_volume_m3, P_ATM
        prm[kn.P_LO], prm[kn.P_STEP] = mp.lo, mp.step
        self.prm = prm
        tool = np.asarray(model.robot.tool_offset, dtype=float)
        self.tool = np.array([1.0, *tool])
        alphas = seg.alphas[1:]
        rows = [[a, 0.0, 0.0, 0.0, m] for a, m in zip(alphas, seg.body_masses)]
        rows.append([1.0, *tool, model.config.tool_mass_kg])
        self._bodies_fixed = np.array(rows)
        self.rest_lengths = np.full(3, F * (seg.l0 + seg.spacer))
        self.set_payload(payload_kg)
        self.D = pr.column_damping_Ns_per_m * np.eye(3)
        self.pinned = pr.statics == "fk"
        rb = model.robot
        LB, LM = rb._tables
        W = st.load_work(1, F)
        self.fkc = (rb._sg, rb._fr, LM, LB, np.zeros((1, 3)), np.zeros(3), W[6], W[7], W[10])
        self._RT = np.ascontiguousarray(np.asarray(model.base, dtype=float)[:3, :3].T)
        self._default_pneumatics = PneumaticParams()
        # the pin's state: eq. 35's equilibrium and chord Jacobian (warm starts), the bias of a key
        self._pin_l = self.rest_lengths.copy()
        self._pin_J = np.full((3, 3), np.nan)
        self._pin_r = np.zeros(4)
        self._bias = np.zeros(3)
        self._bias_key: tuple | None = None

    # ------------------------------------------------------------------ inertia
    def _body_jacobians(self, z):
        """(n_bodies, 3, 3) Jacobians dx_b/dz of the bodies at configuration ``z``."""
        out = np.zeros((self.bodies.shape[0], 9))
        pos = np.zeros(3)
        for b, row in enumerate(self.bodies):
            kn.arc_point(row[0], row[1], row[2], row[3], z[0], z[1], z[2], pos, out[b])
        return out.reshape(-1, 3, 3)

    def set_payload(self, payload_kg: float) -> None:
        """Mass (kg) at the tool point besides the tool: in gravity and in the mass matrix."""
        if not (math.isfinite(payload_kg) and payload_kg >= 0):
            raise DesignError(f"dynamics: payload_kg = {payload_kg!r} must be a finite number >= 0")
        self.payload_kg = float(payload_kg)
        self.bodies = self._bodies_fixed.copy()
        self.bodies[-1, 4] += self.payload_kg
        z_ref = self.B @ self.rest_lengths
        J = self._body_jacobians(z_ref) @ self.B  # d x_b / d l
        self.M = np.einsum("b,bik,bil->kl", self.bodies[:, 4], J, J)

    # ------------------------------------------------------------------ potential
    def potential(self, l, p, gas: bool = False) -> tuple[float, np.ndarray]:
        """(W (J), grad W (3,) N) at column lengths ``l`` (m); ``p``: held gauge pressures (Pa) or,
        with ``gas``, chamber contents ``c = P_abs V`` (Pa m^3)."""
        g = np.zeros(3)
        W = kn.potential(np.asarray(l, dtype=float), np.asarray(p, dtype=float), gas, self.prm,
                         self.maps.table, self.bodies, g, np.empty(12))
        return W, g

    def chamber_volume(self, l) -> np.ndarray:
        """Volume (m^3) of each channel's chambers (its column's OCMs plus the dead volume)."""
        return np.array([kn.chamber_volume(float(l[i]), i, self.prm, self.maps.table) for i in range(3)])

    def content(self, l, pressure_Pa) -> np.ndarray:
        """Chamber contents ``c = P_abs V`` (Pa m^3) at lengths ``l`` and gauge pressures."""
        return (np.asarray(pressure_Pa, dtype=float) + P_ATM) * self.chamber_volume(l)

    def pressure(self, l, c) -> np.ndarray:
        """Gauge pressures (Pa) of chamber contents ``c`` at lengths ``l``."""
        return np.asarray(c, dtype=float) / self.chamber_volume(l) - P_ATM

    def tool_force(self, f_world) -> np.ndarray:
        """A world-frame force at the tool point (3,) N in the base frame."""
        return self._RT @ np.asarray(f_world, dtype=float)

    def eq35_force(self, l, p, gas: bool = False, f_base=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Eq. 35's floor-by-floor generalised force (3,) N at column lengths ``l`` (m)
        (:func:`ocm.dynamics.kernels.fk_force`): zero exactly at ``Robot.fk``'s pose; not a gradient."""
        out = np.zeros(3)
        kn.fk_force(np.asarray(l, dtype=float), np.asarray(p, dtype=float), gas, np.asarray(f_base, dtype=float),
                    self.prm, self.maps.table, self.bodies, self.fkc, out)
        return out

    def bias(self, p, gas: bool = False, f_base=(0.0, 0.0, 0.0)) -> np.ndarray:
        """The constant generalised force (3,) N that puts the potential's equilibrium at eq. 35's
        for held pressures or chamber contents ``p`` and tool force ``f_base`` (base frame, N)
        (:func:`ocm.dynamics.kernels.pin`; zeros with ``statics="potential"``)."""
        if not self.pinned:
            return np.zeros(3)
        p, fb = np.asarray(p, dtype=float), np.asarray(f_base, dtype=float)
        key = (p.tobytes(), bool(gas), fb.tobytes(), self.payload_kg)
        if key != self._bias_key:
            self._bias_key = None  # the kernel writes the bias in place
            step = kn.pin(self._pin_l, p, gas, fb, self.prm, self.maps.table, self.bodies, self.tool, self.fkc,
                          1e-12, kn.PIN_ITER, self._pin_J, self._pin_r, self._bias)
            if not (step < 1e-12 and np.isfinite(self._bias).all()):
                self._reset_pin()
                raise DesignError(f"dynamics: eq. 35's equilibrium not found at p = {p.tolist()}"
                                  f"{' (chamber contents, Pa m^3)' if gas else ' Pa'}, tool force {fb.tolist()} N")
            self._bias_key = key
        return self._bias.copy()

    def _reset_pin(self) -> None:
        """After a failed pin: start the next one from rest length with a fresh Jacobian."""
        self._pin_l[:], self._pin_J[0, 0] = self.rest_lengths, np.nan

    def force(self, l, p, gas: bool = False, f_base=(0.0, 0.0, 0.0)) -> np.ndarray:
        """The model's generalised force (3,) N at column lengths ``l``: ``grad W - Q_tool - bias``,
        the loads minus the OCMs' push minus the tool force's share; zero at a static equilibrium."""
        l, fb = np.asarray(l, dtype=float), np.asarray(f_base, dtype=float)
        Q = np.zeros(3)
        kn.generalised_force(l, fb, self.prm, self.tool, Q, np.empty(12))
        return self.potential(l, p, gas)[1] - Q - self.bias(p, gas, fb)

    def hessian(self, l, p, gas: bool = False, h: float = 1e-7) -> np.ndarray:
        """Stiffness ``K = d^2 W/dl^2`` (3, 3) N/m by central differences of the gradient, symmetrised
        (the constant bias adds none; the geometric stiffness of a tool force is left out: this is
        the small-oscillation stiffness without one, and Newton's matrix in :meth:`static`)."""
        l = np.asarray(l, dtype=float)
        K = np.zeros((3, 3))
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            K[:, j] = (self.potential(l + e, p, gas)[1] - self.potential(l - e, p, gas)[1]) / (2 * h)
        return 0.5 * (K + K.T)

    def static(self, p, gas: bool = False, f_base=(0.0, 0.0, 0.0), l0=None, tol: float = 1e-12) -> np.ndarray:
        """Column lengths (3,) m where :meth:`force` is zero (the model's static equilibrium: eq. 35's,
        ``Robot.fk``'s, with ``statics="fk"``) at held pressures or chamber contents ``p``, tool force
        ``f_base`` (base frame, N). Newton from ``l0``."""
        l = np.array(self.rest_lengths if l0 is None else l0, dtype=float)
        for _ in range(100):
            dl = np.clip(np.linalg.solve(self.hessian(l, p, gas), -self.force(l, p, gas, f_base)), -0.005, 0.005)
            l = l + dl
            if np.abs(dl).max() < tol:
                return l
        raise DesignError(f"dynamics: static equilibrium not found at p = {np.asarray(p).tolist()} "
                          f"(last step {np.abs(dl).max():.3g} m)")

    def modes(self, l, p, gas: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(frequencies (3,) Hz ascending, mode shapes (3, 3) columns) of small oscillations about
        ``l``: the eigenvalues of ``M^-1 K`` (undamped)."""
        w2, vec = np.linalg.eig(np.linalg.solve(self.M, self.hessian(l, p, gas)))
        order = np.argsort(w2.real)
        return np.sqrt(w2.real[order]) / (2 * np.pi), vec.real[:, order]

    def energy(self, l, v, p, gas: bool = False, f_base=(0.0, 0.0, 0.0)) -> float:
        """``v.M v/2 + W - f . x_tool - bias . l`` (J) with the tool force ``f_base`` (base frame, N):
        the invariant of an undamped step."""
        l, v, fb = (np.asarray(x, dtype=float) for x in (l, v, f_base))
        tool = kn.generalised_force(l, fb, self.prm, self.tool, np.zeros(3), np.empty(12))
        return 0.5 * float(v @ self.M @ v) + self.potential(l, p, gas)[0] + tool - float(self.bias(p, gas, fb) @ l)

    def step(self, l, v, p, gas: bool = False, f_base=(0.0, 0.0, 0.0), damping: bool = True) -> int:
        """One step of ``dt_s`` (in place on ``l``, ``v``; returns the Newton iterations)."""
        pr = self.params
        D = self.D if damping else np.zeros((3, 3))
        p, fb = np.asarray(p, dtype=float), np.asarray(f_base, dtype=float)
        return kn.dg_step(l, v, p, gas, fb, self.bias(p, gas, fb), pr.dt_s, self.M, D, self.prm, self.maps.table,
                          self.bodies, self.tool, pr.tol_m, pr.max_iter)

    def advance(self, l, v, c, p0, p1, n: int, f_base=(0.0, 0.0, 0.0), pneumatics=None) -> np.ndarray:
        """``n`` steps with the regulator outputs moving linearly from ``p0`` to ``p1`` (gauge Pa),
        the chambers filling through the tubes (:func:`ocm.dynamics.pneumatics.advance`; the bias
        from each step's chamber contents); in place on ``l``, ``v``, ``c``. Returns the
        chambers' gauge pressures (3,) Pa at the end."""
        pn = pneumatics or self._default_pneumatics
        pr, out = self.params, np.zeros(3)
        self._bias_key = None  # the kernel moves the pin's state
        worst = pn_advance(l, v, c, np.asarray(p0, dtype=float), np.asarray(p1, dtype=float), int(n), pr.dt_s,
                   pn.conductance, pn.flow_limit(P_ATM), np.asarray(f_base, dtype=float), self.M, self.D, self.prm,
                   self.maps.table, self.bodies, self.tool, pr.tol_m, pr.max_iter, self.pinned, self.fkc,
                   self._pin_l, self._pin_J, self._pin_r, self._bias, out)
        if worst < 0:
            self._reset_pin()
            raise DesignError(f"dynamics: eq. 35's equilibrium lost with the chambers at "
                              f"{self.pressure(l, c).tolist()} Pa")
        return out

    def pose(self, l):
        """(configuration (S, ux, uy), tool position world (3,) m) of column lengths ``l``."""
        from ocm.robot.segment import lengths_to_su, tool_position

        g = self.model.geometry
        su = lengths_to_su(list(map(float, l)), g.directions, g.d)
        return np.array(su), np.array(tool_position(su, g))
