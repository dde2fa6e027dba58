"""End conditions, loading and the Newton solver of the N-layer stack.

Coordinates. Every node has coordinates ``y`` in its own frame, ``X = o + F y``
(identity frames, except the end rings when they breathe: cylindrical frames, turned
with the top plate when it rotates). Each ``y`` component is either fixed or a degree
of freedom; several components may share one degree of freedom (a rigid ring's axial
position, the top plate's axial position ``w``). Degrees of freedom are numbered in
node order, so the tangent is banded by layer and is solved as a band matrix
(``scipy.linalg.solve_banded``): the cost of a Newton step grows linearly with N.

End conditions (``ends``):

* ``"plates"`` (default): both end rings bonded to rigid plates, as the device is
  built; the base plate is fixed, the top plate moves along the axis (length or force
  control) or is rotated about an axis in its plane (bending).
* ``"free"``: the end rings breathe: each end-ring node moves radially in its plate's
  plane, its tangential and normal components held by the plate. The tangential holds
  at n >= 3 nodes remove exactly the in-plane rigid-body modes (translation, spin); in
  axial loading they carry no load (n-fold symmetry), in bending they take the plate's
  lateral reaction symmetrically.

Corner-ring freedom (``rings``): ``"free"`` (default) lets every shared ring deform in
3-D; ``"rigid"`` holds each shared ring to its regular n-gon of circumradius R, free to
move axially only, which is the per-layer model's assumption (axial loading only).

Signs: ``force`` F_A = -dPi/dl (push positive, the actuator issue's convention);
``moment`` = +dPi/dphi for a rotation of the top plate about its in-plane axis through
its centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg as sl

from ocm.design import Design
from ocm.errors import ConvergenceError, RangeError
from ocm.stack.energy import FOLD_LIMIT, StackModel, enclosed_volume, reduced_system
from ocm.stack.mesh import StackMesh

ENDS = ("plates", "free")
RINGS = ("free", "rigid")
P_ATM = 101_325.0  # Pa, ambient pressure for the sealed (isothermal) chamber
P_MIN = -P_ATM  # gauge pressure of absolute vacuum
MAX_STEP = 1e-3  # m, largest length increment of a path (the 1 mm)
PRESSURE_STEP = 10_000.0  # Pa, first pressure increment of a ramp
MAX_HALVINGS = 12


def rotation(axis, angle: float) -> np.ndarray:
    """Rotation matrix about the unit vector ``axis`` by ``angle`` (rad), Rodrigues."""
    a = np.asarray(axis, float)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


@dataclass(frozen=True)
class Gas:
    """A sealed chamber: a fixed mass of air, isothermal ideal gas, sealed at gauge
    pressure ``P_seal`` (Pa) and volume ``V_seal`` (m^3).

    Potential of the gas relative to the atmosphere: Pi_gas(V) = -C ln(V/V_seal) +
    p_atm (V - V_seal) with C = (P_seal + p_atm) V_seal, so dPi_gas/dV = -P(V), the gauge
    pressure P(V) = C/V - p_atm, and d2Pi_gas/dV2 = C/V^2 (the chamber's stiffness).
    """

    P_seal: float
    V_seal: float

    @property
    def C(self) -> float:
        return (self.P_seal + P_ATM) * self.V_seal

    def __call__(self, V: float):
        """(Pi_gas, dPi_gas/dV, d2Pi_gas/dV2) at volume V (inf outside V > 0)."""
        if not V > 0.0:
            return math.inf, math.inf, math.inf
        return -self.C * math.log(V / self.V_seal) + P_ATM * (V - self.V_seal), -self.pressure(V), self.C / V**2

    def pressure(self, V: float) -> float:
        """Gauge pressure (Pa) at chamber volume V."""
        return self.C / V - P_ATM


@dataclass
class StackState:
    """One equilibrium of the stack (SI units). ``heights``: distance of consecutive ring
    centres (N,), base layer first; ``ring_radii``: distance of each corner node from its
    ring's centre (N+1, n); ``bar_strain``: (l - l0)/l0 of every bar."""

    length: float
    pressure: float
    force: float
    X: np.ndarray
    q: np.ndarray
    heights: np.ndarray
    ring_radii: np.ndarray
    volume: float
    bar_strain: np.ndarray
    energy: float
    iterations: int
    residual: float
    fold_margin: float
    phi: float = 0.0
    moment: float = 0.0
    s: float = 0.0
    plate_force: np.ndarray | None = None  # bending: force of the actuator on the top plate (N)
    dpi_dphi: float = 0.0  # bending: dPi/dphi along the prescribed plate path (N m)


class _Layout:
    """Degrees of freedom of one end condition and top-plate pose (see the module doc).

    ``pose`` None: axial loading, the top ring's axial components share the last degree
    of freedom ``w`` (the plate's position, = the length). Otherwise ``(c, Q)``: the top
    plate is placed at centre c turned by Q (bending) and has no degree of freedom.
    Attributes: ``cdof`` (n_nodes, 3) degree of freedom of every frame component (-1
    fixed), ``frames``/``offsets`` (X = o + F y), ``y0`` the fixed components, ``n_free``
    the degrees of freedom except ``w``, ``n_dof`` all of them, ``u`` the half band.
    """

    def __init__(self, mesh: StackMesh, ends: str, rings: str, pose=None):
        n, N, nn = mesh.n, mesh.N, mesh.n_nodes
        X0 = mesh.rest_nodes
        R = mesh.design.ring_radius
        ang = 2 * np.pi * np.arange(n) / n
        zero, one = np.zeros(n), np.ones(n)
        cyl = np.stack([np.stack([np.cos(ang), np.sin(ang), zero], -1),
                        np.stack([-np.sin(ang), np.cos(ang), zero], -1),
                        np.stack([zero, zero, one], -1)], axis=-1)  # columns e_r, e_t, e_z
        radial = np.column_stack([R * one, zero, zero])  # a ring node in its cylindrical frame
        frames = np.tile(np.eye(3), (nn, 1, 1))
        offsets = np.zeros((nn, 3))
        y0 = X0.copy()
        free = np.zeros((nn, 3), bool)  # a degree of freedom of its own
        group = np.full((nn, 3), -1)  # components sharing one: ring j (its axial position), N + 1 = w
        W = N + 1
        for j in range(N + 1):
            ring = mesh.ring_nodes(j)
            if j == 0:
                if ends == "free":  # breathing: the radial component free
                    frames[ring], y0[ring] = cyl, radial
                    free[ring, 0] = True
            elif j == N:
                if pose is None:
                    if ends == "free":
                        frames[ring], y0[ring] = cyl, radial + X0[ring, 2:3] * np.array([0.0, 0.0, 1.0])
                        free[ring, 0] = True
                    group[ring, 2] = W
                else:
                    c, Q = pose
                    offsets[ring] = c
                    if ends == "free":
                        frames[ring], y0[ring] = Q @ cyl, radial
                        free[ring, 0] = True
                    else:
                        frames[ring], y0[ring] = Q, np.column_stack([R * np.cos(ang), R * np.sin(ang), zero])
            elif rings == "rigid":
                group[ring, 2] = j
            else:
                free[ring] = True
            if j < N:
                free[3 * n * j + n + np.arange(2 * n)] = True  # middle ring and mid nodes
        # number the degrees of freedom in node order (band structure); w last
        dof = np.full((nn, 3), -1)
        first = {}
        counter = 0
        for i in range(nn):
            for c in range(3):
                if free[i, c]:
                    dof[i, c], counter = counter, counter + 1
                elif 0 <= group[i, c] < W:
                    if group[i, c] not in first:
                        first[group[i, c]], counter = counter, counter + 1
                    dof[i, c] = first[group[i, c]]
        self.n_free = counter
        self.has_control = pose is None
        self.pose = pose
        if self.has_control:
            dof[group == W] = counter
            counter += 1
        self.n_dof = counter
        self.y0 = y0
        self.cdof = dof
        self.framed_nodes = ~np.all(np.isclose(frames, np.eye(3)), axis=(1, 2))
        self.frames = frames
        self.offsets = offsets
        self.framed = bool(self.framed_nodes.any())
        self._free_coords = np.flatnonzero(dof.ravel() >= 0)
        self.u = max(self._span(dof[mesh.bars]), self._span(dof[mesh.hinges]), self._span(dof[mesh.surface]))

    @staticmethod
    def _span(d) -> int:
        """Largest distance between two degrees of freedom of one element (the half band)."""
        d = d.reshape(len(d), -1)
        hi = d.max(axis=1)
        lo = np.where(d >= 0, d, np.iinfo(d.dtype).max).min(axis=1)
        ok = hi >= 0
        return int(np.max(hi[ok] - lo[ok], initial=0))

    def nodes(self, q: np.ndarray) -> np.ndarray:
        """Node coordinates X (n_nodes, 3) of the degrees of freedom q."""
        y = self.y0.copy().ravel()
        y[self._free_coords] = q[self.cdof.ravel()[self._free_coords]]
        y = y.reshape(-1, 3)
        if self.framed:
            return self.offsets + np.einsum("nij,nj->ni", self.frames, y)
        return self.offsets + y

    def dofs_of(self, X: np.ndarray) -> np.ndarray:
        """Degrees of freedom that reproduce X where the layout allows (shared ones averaged)."""
        y = np.einsum("nji,nj->ni", self.frames, X - self.offsets).ravel()
        sel = self._free_coords
        d = self.cdof.ravel()[sel]
        return np.bincount(d, weights=y[sel], minlength=self.n_dof) / np.bincount(d, minlength=self.n_dof)

    def system(self, model: StackModel, X, dU_dV: float, order: int = 2):
        """(U_bar, U_hinge, V, fold margin, gradient, dV/dq, band tangent) at X, reduced to
        the degrees of freedom (compiled assembly, pressure stiffness included)."""
        ref, m = model.ref, model.mesh
        return reduced_system(
            X, m.bars, m.hinges, m.surface, ref.bar_length, ref.hinge_angle, ref.fold_lo, ref.fold_hi,
            model.k_b, model.k_h, float(dU_dV), self.frames, self.framed_nodes, self.cdof, self.u, self.n_dof, order,
        )


@dataclass
class _Result:
    q: np.ndarray
    energy: float
    volume: float
    margin: float
    g: np.ndarray
    gv: np.ndarray
    iterations: int
    residual: float
    converged: bool
    tangent: np.ndarray | None  # dq/dw of the free dofs from the last factorised tangent


class Stack:
    """The full N-layer bar-and-hinge model of one design (see the module doc).

    ``ring_creases``: the creases along the shared rings fold with stiffness k_h (on by
    default); ``ends``: ``"plates"`` or ``"free"``; ``rings``: ``"free"`` or ``"rigid"``
    (per-layer model's ring freedom); ``fold_limit``: theta1 of the fold-stiffening law
    (rad, None for the linear law of eq. 6); ``tol``: residual tolerance relative to the
    force scale k_b L + |P| L^2 (N).
    """

    def __init__(
        self,
        design: Design,
        ring_creases: bool = True,
        ends: str = "plates",
        rings: str = "free",
        fold_limit: float | None = FOLD_LIMIT,
        tol: float = 1e-10,
        max_iter: int = 30,
    ):
        if ends not in ENDS:
            raise RangeError(f"ends = {ends!r}: must be one of {ENDS}")
        if rings not in RINGS:
            raise RangeError(f"rings = {rings!r}: must be one of {RINGS}")
        self.design = design
        self.ends, self.rings = ends, rings
        self.mesh = StackMesh(design, ring_creases)
        self.model = StackModel(self.mesh, fold_limit)
        self.tol, self.max_iter = tol, max_iter

    @cached_property
    def axial_layout(self) -> _Layout:
        """Degrees of freedom of axial loading (the top plate's axial position last)."""
        return _Layout(self.mesh, self.ends, self.rings)

    def counts(self) -> dict:
        """Node, bar, hinge (and shared-ring crease) and facet counts."""
        return self.mesh.counts()

    # --- checks ---------------------------------------------------------------------
    def check_length(self, length) -> np.ndarray:
        """Lengths must be finite and inside the geometric range (0, N h_max] (m)."""
        arr = np.atleast_1d(np.asarray(length, float))
        d = self.design
        top = d.N * d.h_max
        bad = ~np.isfinite(arr) | (arr <= 0) | (arr > top)
        if np.any(bad):
            raise RangeError(
                f"length {arr[bad][0]:.6g} m outside the geometric range (0, {top:.6g}] m = "
                f"(0, N L tan(theta_d)] of design {d.name!r}"
            )
        return arr

    @staticmethod
    def check_pressure(P) -> float:
        """A gauge pressure (Pa) must be finite and not below absolute vacuum."""
        P = float(P)
        if not math.isfinite(P) or P < P_MIN:
            raise RangeError(f"pressure {P!r} Pa must be finite and at least {P_MIN} Pa (absolute vacuum)")
        return P

    def phi_max(self, length: float) -> float:
        """Fold limit of bending at backbone length s (rad): s / R, where the radius of
        curvature s/phi reaches the ring radius and the inner side of every layer folds
        flat (delta_l = h/2, eq. 15 text; the per-layer model's limit)."""
        return length / self.design.ring_radius

    # --- Newton ---------------------------------------------------------------------
    def _scale(self, P: float) -> float:
        d = self.design
        return d.k_b_N_per_m * d.L_m + abs(P) * d.L_m**2

    def _newton(self, lay: _Layout, q, P, gas=None, load=None) -> _Result:
        """Newton with a line search on |residual|^2 at fixed top plate (load None) or
        under the axial load ``load`` (N, push positive; w free)."""
        nf = lay.n_free if load is None else lay.n_dof
        tol = self.tol * self._scale(P if gas is None else gas.P_seal)
        q = q.copy()

        def state(q, order):
            X = lay.nodes(q)
            dU_dV = -P if gas is None else gas(enclosed_volume(X, self.mesh.surface))[1]
            Ub, Uh, V, margin, g, gv, ab = lay.system(self.model, X, dU_dV, order)
            U_p = -P * (V - self.model.ref.volume) if gas is None else gas(V)[0]
            r = g[:nf].copy()
            if load is not None:
                r[-1] += load
            return (Ub + Uh + U_p, V, margin), g, gv, ab, r

        E, g, gv, ab, r = state(q, 2)  # a start point almost always needs a correction
        res = float(np.max(np.abs(r)))
        tangent, it = None, 0
        while math.isfinite(res):
            if res <= tol:
                return _Result(q, *E, g, gv, it, res, True, tangent)
            if it == self.max_iter:
                break
            it += 1
            if ab.shape[0] == 1:  # tangent not yet evaluated at this point
                E, g, gv, ab, r = state(q, 2)
            cols = [-r]
            if load is None and lay.has_control:  # also the tangent dq/dw for a predictor
                cols.append(-self._band_column(ab, lay, nf))
            try:
                sol = self._solve(lay, ab, nf, np.column_stack(cols), gv, None if gas is None else gas(E[1])[2])
            except (np.linalg.LinAlgError, ValueError):
                break
            step = sol[:, 0]
            if sol.shape[1] > 1:
                tangent = sol[:, 1]
            alpha, accepted, phi0 = 1.0, False, float(r @ r)
            for _ in range(MAX_HALVINGS + 8):  # backtracking on the merit |r|^2 (Armijo)
                qt = q.copy()
                qt[:nf] += alpha * step
                trial = state(qt, 1)
                rt = trial[-1]
                if np.all(np.isfinite(rt)) and float(rt @ rt) <= (1 - 2e-4 * alpha) * phi0:
                    accepted = True
                    break
                alpha *= 0.5
            if not accepted:
                break
            q, (E, g, gv, ab, r) = qt, trial
            res = float(np.max(np.abs(r)))
        return _Result(q, *E, g, gv, it, res, False, tangent)

    @staticmethod
    def _solve(lay: _Layout, ab, nf: int, rhs, gv, c_gas):
        """Solve K x = rhs with the band tangent of the first nf dofs; with a sealed chamber
        K + c_gas dV dV^T by Sherman-Morrison (the rank-one term is dense)."""
        if c_gas is None:
            return sl.solve_banded((lay.u, lay.u), ab[:, :nf], rhs, check_finite=False)
        sol = sl.solve_banded((lay.u, lay.u), ab[:, :nf], np.column_stack([rhs, gv[:nf]]), check_finite=False)
        z, x = sol[:, -1], sol[:, :-1]
        return x - np.outer(z, c_gas * (gv[:nf] @ x) / (1.0 + c_gas * gv[:nf] @ z))

    def _tangent(self, q, P, gas=None):
        """dq/dw of the free dofs and the axial stiffness dF_A/dl along the equilibrium path
        at the axial state q (exact: K_qq t = -K_qw, dF/dl = -(K_ww + K_wq t))."""
        lay = self.axial_layout
        X = lay.nodes(q)
        V = enclosed_volume(X, self.mesh.surface)
        dU_dV = -P if gas is None else gas(V)[1]
        *_, gv, ab = lay.system(self.model, X, dU_dV, 2)
        nf = lay.n_free
        col = self._band_column(ab, lay, nf)
        t = self._solve(lay, ab, nf, -col[:, None], gv, None if gas is None else gas(V)[2])[:, 0]
        k_ww = ab[lay.u, nf] + (0.0 if gas is None else gas(V)[2] * gv[nf] ** 2)
        k_wq = col + (0.0 if gas is None else gas(V)[2] * gv[nf] * gv[:nf])
        return t, -(k_ww + k_wq @ t)

    @staticmethod
    def _band_column(ab, lay: _Layout, nf: int) -> np.ndarray:
        """Column nf (the top plate's axial dof) of the band matrix, rows 0..nf-1."""
        u = lay.u
        col = np.zeros(nf)
        rows = np.arange(max(0, nf - u), nf)
        col[rows] = ab[u + rows - nf, nf]
        return col

    def _fail(self, what: str, res: _Result, P: float):
        raise ConvergenceError(
            f"{what}: Newton did not converge after {res.iterations} iterations, residual "
            f"{res.residual:.3g} N (tolerance {self.tol * self._scale(P):.3g} N); "
            "the pressure may admit no equilibrium or the step is too large"
        )

    # --- states ---------------------------------------------------------------------
    def rest_state(self) -> StackState:
        """The manufactured state (length l0, P = 0): zero force and zero energy."""
        lay = self.axial_layout
        q = lay.dofs_of(self.mesh.rest_nodes)
        return self._state(lay, self._newton(lay, q, 0.0), 0.0, None)

    def _state(self, lay: _Layout, res: _Result, P: float, gas, bend=None) -> StackState:
        """The outputs of a converged result; ``bend`` = (phi, length, axis, dc/dphi) for bending."""
        X = lay.nodes(res.q)
        mesh, N = self.mesh, self.design.N
        rings = np.stack([X[mesh.ring_nodes(j)] for j in range(N + 1)])
        centres = rings.mean(axis=1)
        b = mesh.bars
        lb = np.linalg.norm(X[b[:, 1]] - X[b[:, 0]], axis=1)
        if bend is None:
            phi, length, force, moment, plate_force, dpi = 0.0, float(res.q[-1]), float(-res.g[-1]), 0.0, None, 0.0
        else:  # reactions of the top plate from the node-coordinate gradient
            phi, length, axis, dc = bend
            c, Q = lay.pose
            top = mesh.ring_nodes(N)
            grad = self.model.evaluate(X, P, order=1, gas=gas).grad[top]
            plate_force = -grad.sum(axis=0)
            force = float(plate_force @ Q[:, 2])
            moment = float(axis @ np.sum(np.cross(X[top] - c, grad), axis=0))
            dpi = moment - float(plate_force @ dc)
        return StackState(
            length=length, pressure=float(P if gas is None else gas.pressure(res.volume)), force=force,
            X=X, q=res.q, heights=np.linalg.norm(np.diff(centres, axis=0), axis=1),
            ring_radii=np.linalg.norm(rings - centres[:, None, :], axis=2), volume=res.volume,
            bar_strain=lb / self.model.ref.bar_length - 1.0, energy=res.energy, iterations=res.iterations,
            residual=res.residual, fold_margin=res.margin, phi=phi, moment=moment,
            s=float(np.linalg.norm(centres[-1] - centres[0])) if bend is None else backbone_length(rings),
            plate_force=plate_force, dpi_dphi=dpi,
        )

    def _predict(self, res: _Result, l_to: float, tangent, prev) -> np.ndarray:
        """Predictor for the next length: the tangent dq/dw, corrected by the curvature that
        the previous converged state ``prev`` implies (second order in the step)."""
        q = res.q.copy()
        nf = self.axial_layout.n_free
        dl = l_to - q[-1]
        if tangent is not None:
            q[:nf] += tangent * dl
            back = 0.0 if prev is None else prev[-1] - res.q[-1]
            if abs(back) > 0.1 * abs(dl):  # a genuine previous step, not a restart in place
                q[:nf] += (prev[:nf] - res.q[:nf] - tangent * back) * (dl / back) ** 2
        q[-1] = l_to
        return q

    def _march(self, res: _Result, l_to: float, P, gas, tangent, prev=None, max_step=MAX_STEP):
        """Move the top plate from res to l_to in steps of at most max_step, halving on
        failure. Returns the last result, its tangent and the state before it."""
        start = float(res.q[-1])
        steps = max(1, math.ceil(abs(l_to - start) / max_step - 1e-9))
        targets = list(start + (l_to - start) * np.arange(1, steps + 1) / steps)
        halvings = 0
        if tangent is None:
            tangent = self._tangent(res.q, P, gas)[0]
        while targets:
            new = self._newton(self.axial_layout, self._predict(res, targets[0], tangent, prev), P, gas)
            if new.converged:
                tangent = new.tangent if new.tangent is not None else tangent
                prev, res = res.q, new
                targets.pop(0)
                continue
            halvings += 1
            if halvings > MAX_HALVINGS:
                self._fail(f"length {targets[0]:.6g} m at P = {P:.6g} Pa", new, P)
            prev = None
            targets.insert(0, 0.5 * (float(res.q[-1]) + targets[0]))
        return res, tangent, prev

    def _pressurise(self, res: _Result, P_from: float, P_to: float) -> _Result:
        """Ramp the pressure at fixed length (steps doubled after a success, halved after a
        failure); when no equilibrium exists, report the last pressure that had one."""
        lay = self.axial_layout
        P, dP, halvings = P_from, math.copysign(PRESSURE_STEP, P_to - P_from), 0
        while P != P_to:
            target = P_to if abs(P_to - P) <= abs(dP) else P + dP
            new = self._newton(lay, res.q, target)
            if new.converged:
                res, P, dP = new, target, 2 * dP
                continue
            halvings += 1
            dP = 0.5 * (target - P)
            if halvings > MAX_HALVINGS:
                raise ConvergenceError(
                    f"no equilibrium at P = {target:.6g} Pa (length {res.q[-1]:.6g} m): the pressure ramp "
                    f"stalled after {P:.6g} Pa (last step {dP:.3g} Pa, residual {new.residual:.3g} N); "
                    "the chamber bursts the model at this pressure"
                )
        return res

    def solve(self, length: float, pressure: float = 0.0, start: StackState | None = None) -> StackState:
        """Equilibrium at prescribed length (m) and gauge pressure (Pa), displacement control."""
        return self.path([length], pressure, start=start)[0]

    def path(self, lengths, pressure: float = 0.0, start: StackState | None = None, sealed: bool = False,
             progress=None) -> list[StackState]:
        """Equilibria along prescribed lengths (m) at gauge pressure P (Pa).

        Starts from ``start`` or from the rest state pressurised at l0, marches to each
        length in steps of at most 1 mm (halved on failure) with a tangent predictor; the
        displacement control follows the force-length curve through its turning points
        (snap-through under load control). ``sealed``: the valves shut at the first length
        and pressure; the chamber then holds a fixed mass of air (isothermal) and the
        pressure follows the volume. ``progress``: a callable invoked once per state.
        """
        lengths = self.check_length(lengths)
        P = self.check_pressure(pressure)
        lay = self.axial_layout
        if start is None:
            res = self._newton(lay, lay.dofs_of(self.mesh.rest_nodes), 0.0)
            res = self._pressurise(res, 0.0, P)
        else:
            q = lay.dofs_of(start.X)
            q[-1] = start.length
            res = self._newton(lay, q, start.pressure)
            if not res.converged:
                self._fail("restart", res, start.pressure)
            res = self._pressurise(res, start.pressure, P)
        res, tangent, prev = self._march(res, float(lengths[0]), P, None, res.tangent)
        gas = None
        if sealed:  # same equilibrium, potential now that of the shut-in air
            gas = Gas(P, res.volume)
            res = self._newton(lay, res.q, P, gas)
        out = []
        for i, l in enumerate(lengths):
            if i:
                res, tangent, prev = self._march(res, float(l), P, gas, tangent, prev)
            out.append(self._state(lay, res, P, gas))
            if progress is not None:
                progress(out[-1])
        return out

    def solve_force(self, force: float, pressure: float = 0.0, start: StackState | None = None) -> StackState:
        """Equilibrium under a prescribed axial load (N, push positive: the compressive load
        the actuator carries) at pressure P, from ``start`` (default: the pressurised rest
        state). The top plate's position is free; the load enters as +F w in the potential."""
        P = self.check_pressure(pressure)
        if not math.isfinite(force):
            raise RangeError(f"force {force!r} N must be finite")
        st = start if start is not None else self.solve(self.design.l0_m, P)
        lay = self.axial_layout
        q = lay.dofs_of(st.X)
        q[-1] = st.length
        res = self._newton(lay, q, P, load=float(force))
        if not res.converged:
            self._fail(f"axial load {force:.6g} N at P = {P:.6g} Pa", res, P)
        length = float(res.q[-1])
        self.check_length(length)
        return self._state(lay, res, P, None)

    # --- bending --------------------------------------------------------------------
    def _bend_pose(self, phi: float, length: float, direction: float):
        """Top-plate pose at bending angle phi: the plate centre at the end of a circular
        backbone of arc length s = ``length`` (eqs. 13-14, the per-layer model's constant
        s), the plate turned by phi about the in-plane axis normal to the bending direction
        ``direction`` (rad from +x). Returns (centre, rotation, axis, d centre/d phi)."""
        b = np.array([math.cos(direction), math.sin(direction), 0.0])
        axis = np.array([-math.sin(direction), math.cos(direction), 0.0])
        ez = np.array([0.0, 0.0, 1.0])
        if abs(phi) < 1e-4:  # series of (1 - cos phi)/phi and sin(phi)/phi and their slopes
            f, g = phi / 2 - phi**3 / 24, 1 - phi**2 / 6
            df, dg = 0.5 - phi**2 / 8, -phi / 3
        else:
            f, g = (1 - math.cos(phi)) / phi, math.sin(phi) / phi
            df, dg = (phi * math.sin(phi) - 1 + math.cos(phi)) / phi**2, (phi * math.cos(phi) - math.sin(phi)) / phi**2
        return length * (f * b + g * ez), rotation(axis, phi), axis, length * (df * b + dg * ez)

    def bend(self, phis, length: float, pressure: float = 0.0, direction: float = 0.0,
             progress=None) -> list[StackState]:
        """Prescribed rotations phi (rad, increasing from 0) of the top plate at backbone
        length l (m) and pressure P (Pa): the plate centre follows a constant-curvature arc
        of length l (the per-layer model's constant s). ``moment`` is the reaction moment
        about the plate's in-plane axis through its centre, ``dpi_dphi`` the derivative of
        the potential along the prescribed plate path (the per-layer model's M) and ``s``
        the backbone length through the ring centres."""
        if self.rings == "rigid":
            raise RangeError("rings = 'rigid' holds the shared rings to axial motion: an axial-only option")
        phis = np.atleast_1d(np.asarray(phis, float))
        length = float(self.check_length(length)[0])
        P = self.check_pressure(pressure)
        pmax = self.phi_max(length)
        bad = ~np.isfinite(phis) | (phis < 0) | (phis >= pmax)
        if np.any(bad):
            raise RangeError(
                f"bending angle {phis[bad][0]:.6g} rad outside [0, {pmax:.6g}) at length {length:.6g} m: the "
                "inner side of every layer folds flat at phi = s/R (the fold limit)"
            )
        if np.any(np.diff(phis) < 0):
            raise RangeError("bending angles must be given in increasing order (a continuation path)")
        straight = self.solve(length, P)
        X = straight.X
        out, phi_done = [], 0.0
        max_dphi = 0.02
        for phi in phis:
            steps = max(1, math.ceil((phi - phi_done) / max_dphi - 1e-9))
            targets = list(phi_done + (phi - phi_done) * np.arange(1, steps + 1) / steps) if phi > phi_done else [phi]
            halvings = 0
            while targets:
                c, Q, axis, dc = self._bend_pose(float(targets[0]), length, direction)
                lay = _Layout(self.mesh, self.ends, self.rings, pose=(c, Q))
                res = self._newton(lay, lay.dofs_of(X), P)
                if res.converged:
                    X, phi_done = lay.nodes(res.q), float(targets.pop(0))
                    continue
                halvings += 1
                if halvings > MAX_HALVINGS:
                    self._fail(f"bending angle {targets[0]:.6g} rad at length {length:.6g} m", res, P)
                targets.insert(0, 0.5 * (phi_done + targets[0]))
            out.append(self._state(lay, res, P, None, bend=(float(phi), length, axis, dc)))
            if progress is not None:
                progress(out[-1])
        return out

    # --- derived quantities -----------------------------------------------------------
    def stability(self, state: StackState) -> float:
        """Smallest eigenvalue (N/m) of the tangent at fixed length and pressure of an axial
        state: negative means the equilibrium is unstable (it is a saddle of Pi)."""
        lay = self.axial_layout
        ab = lay.system(self.model, state.X, -state.pressure, 2)[6]
        nf, u = lay.n_free, lay.u
        upper = ab[: u + 1, :nf]  # rows 0..u of the band hold the upper triangle
        return float(sl.eig_banded(upper, lower=False, eigvals_only=True, select="i", select_range=(0, 0))[0])


    def force_parts(self, state: StackState) -> dict[str, float]:
        """The axial force split by what carries it along the equilibrium path:
        F_part = -dPi_part/dl with dX/dl = dX/dw + dX/dq dq/dw (exact; they sum to F_A).
        Keys: bars, layer_creases, ring_creases, pressure."""
        lay, q = self.axial_layout, state.q
        dq = np.append(self._tangent(state.q, state.pressure)[0], 1.0)
        dX = lay.nodes(q + dq) - lay.nodes(q)  # X is affine in q
        parts = self.model.gradient_parts(state.X, state.pressure)
        return {k: float(-np.sum(v * dX)) for k, v in parts.items()}


def backbone_length(rings: np.ndarray) -> float:
    """Backbone length through the ring centres (m): per layer the circular arc between
    consecutive centres whose end tangents are the ring normals, s_j = d_j (psi_j/2) /
    sin(psi_j/2) with d_j the chord and psi_j the angle between the normals (eq. 14)."""
    centres = rings.mean(axis=1)
    rel = rings - centres[:, None, :]
    normals = np.sum(np.cross(rel, np.roll(rel, -1, axis=1)), axis=1)
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    cosang = np.clip(np.sum(normals[1:] * normals[:-1], axis=1), -1.0, 1.0)
    psi = np.arccos(cosang)
    d = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    half = psi / 2
    ratio = np.where(half > 1e-12, half / np.sin(np.where(half > 1e-12, half, 1.0)), 1.0)
    return float(np.sum(d * ratio))
