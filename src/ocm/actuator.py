"""The per-layer OCM model: axial force F_A(eps, P) (eqs. 1, 5-9) and bending moment
F_B(phi, s) (eqs. 10-21).

All N layers deform alike (the paper's uniform-deformation assumption), so the
actuator's potential is N times that of one layer of height h = l/N. The end rings
keep their shape; the free inner coordinates of a layer, the middle-ring radius ``r``
and the mid-node radius ``rho``, either minimise the potential at fixed h with the
pressure work included (``inner="relaxed"``, the default), or follow the documented
kinematic path with diagonals and middle half-edges inextensible
(``inner="prescribed"``; then F is exactly affine in P).

Signs (docs/model.md): ``F_A = -dPi/dl`` is the axial force the actuator exerts on its
end plates, push positive; equivalently the compressive load it carries in
equilibrium. ``M = dPi/dphi`` is the bending moment it carries at bending angle phi.
Inputs broadcast; outputs are arrays of the broadcast shape.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ocm import kernels, threads
from ocm.design import Design
from ocm.energy import reference
from ocm.errors import ConvergenceError, RangeError
from ocm.layer import LayerGeometry

INNER_MODES = ("relaxed", "prescribed")
P_MIN = -101_325.0  # Pa: no gauge pressure below absolute vacuum
#: batches of at least this many axial states are solved split over threads (ocm.threads)
PARALLEL_MIN = 2048


def _check_finite(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise RangeError(f"{name} must be finite; got {arr[~np.isfinite(arr)].ravel()[:3]} (NaN or inf)")
    return arr


@dataclass(frozen=True)
class AxialState:
    """Equilibrium of the inner nodes at given strain and pressure (whole actuator, SI)."""

    strain: np.ndarray
    pressure: np.ndarray
    force: np.ndarray  # F_A (N), push positive
    dforce_dl: np.ndarray  # dF_A/dl along the equilibrium path (N/m)
    energy: np.ndarray  # Pi of the whole actuator (J)
    volume: np.ndarray  # chamber volume of the whole actuator (m^3)
    area: np.ndarray  # effective area dF/dP = a dV/dl along the equilibrium path (m^2)
    r: np.ndarray  # middle-ring radius (m)
    rho: np.ndarray  # mid-node radius (m)
    iterations: int


@dataclass(frozen=True)
class BendState:
    """A bent actuator (whole actuator, SI); see docs/model.md "Bending"."""

    phi: np.ndarray  # bending angle of the whole OCM (rad)
    s: np.ndarray  # backbone (axis arc) length (m)
    h: np.ndarray  # layer chord height (m), (s/N) sin(psi/2)/(psi/2)
    delta_l: np.ndarray  # ring offset at lateral distance R (m), eq. 11's delta l
    radius: np.ndarray  # radius of curvature of the whole OCM's axis, s/phi (m), eq. 14
    moment: np.ndarray  # M = dPi/dphi at fixed s (N m), eqs. 20-21
    dmoment_dphi: np.ndarray  # (N m / rad)
    volume_change: np.ndarray  # V(phi) - V(0) at the same s (m^3), Fig. 3B
    energy: np.ndarray  # Pi of the whole actuator (J)


class Actuator:
    """Forward model of one OCM design."""

    def __init__(self, design: Design, inner: str = "relaxed", tol: float = 1e-12, max_iter: int = 60):
        if inner not in INNER_MODES:
            raise RangeError(f"inner = {inner!r}: must be one of {INNER_MODES}")
        self.design = design
        self.inner = inner
        self.geometry = LayerGeometry(design)
        self.rel_tol = tol
        self.max_iter = max_iter
        self._bend_cache: dict[float, tuple] = {}

    # --- reference --------------------------------------------------------------------
    @cached_property
    def rest_radii(self) -> tuple[float, float]:
        """(r0, rho0): the manufactured shape at l0 (kinematic path point at h0)."""
        r, rho = self.geometry.prescribed_radii(self.design.h0)
        return float(r), float(rho)

    @cached_property
    def reference(self):
        """Rest lengths, rest dihedral angles and rest volume of one layer (full mesh)."""
        X0 = self.geometry.nodes(self.design.h0, *self.rest_radii)
        return reference(X0, self.geometry.mesh)

    @cached_property
    def _sym(self):
        """Symmetric mesh and its reference (the same rest values, representatives only)."""
        mesh = self.geometry.symmetric_mesh
        X0 = self.geometry.nodes(self.design.h0, *self.rest_radii)
        return mesh, reference(X0, mesh)

    # --- ranges -----------------------------------------------------------------------
    def check_strain(self, eps, limit: str = "geometric") -> np.ndarray:
        """Validate strains: geometric range (-1, eps*], or the configured operating limits."""
        eps = _check_finite("strain", eps)
        d = self.design
        lo, hi = (-1.0, d.eps_star) if limit == "geometric" else (d.strain_min, d.strain_max)
        bad = (eps <= lo) | (eps > hi) if limit == "geometric" else (eps < lo) | (eps > hi)
        if np.any(bad):
            worst = eps[bad].ravel()[0]
            raise RangeError(
                f"strain {worst:.6g} outside the {limit} range "
                f"{'(' if limit == 'geometric' else '['}{lo:.6g}, {hi:.6g}] of design {d.name!r}"
            )
        return eps

    @staticmethod
    def check_pressure(P) -> np.ndarray:
        P = _check_finite("pressure", P)
        if np.any(P < P_MIN):
            raise RangeError(f"pressure {P.min():.6g} Pa is below absolute vacuum ({P_MIN} Pa gauge)")
        return P

    # --- axial ------------------------------------------------------------------------
    @cached_property
    def _kernel_args(self):
        """Constant inputs of the compiled axial kernel: layout, symmetric mesh, reference."""
        g, d = self.geometry, self.design
        w, u = g.frame_offsets(0.0)
        _, _, kind = g._local
        mesh, ref = self._sym
        return (np.ascontiguousarray(w), np.ascontiguousarray(u), kind.astype(np.int64), d.ring_radius,
                mesh.bars, mesh.hinges, mesh.tets, mesh.bar_weight, mesh.hinge_weight, mesh.tet_weight,
                ref.bar_length, ref.hinge_angle, ref.volume, d.k_b_N_per_m, d.k_h_N)

    def _solve(self, h, P):
        """Inner radii and derivatives of axial states (batch arrays of equal shape).

        Relaxed: damped Newton (exact Hessian, Armijo backtracking) from the kinematic
        path; prescribed: the path itself. Raises ConvergenceError with the residual.
        """
        shape = h.shape
        r0, rho0 = self.geometry.prescribed_radii(h)
        a_p = self.design.pressure_area_scale  # eq. 3: the pressure work a P (V - V0)
        flat = [np.broadcast_to(a, shape).astype(float).ravel() for a in (h, r0, rho0, P * a_p)]
        order = np.lexsort((flat[0], flat[3]))  # along h at each P, so each solve warm-starts
        flat = [np.ascontiguousarray(a[order]) for a in flat]
        relax = self.inner == "relaxed"

        def part(a, b):
            return kernels.axial_batch(*(x[a:b] for x in flat), *self._kernel_args, relax, self.rel_tol,
                                       self.design.L_m, self.max_iter)

        out = [np.concatenate(z) for z in zip(*threads.map_parts(part, order.size, PARALLEL_MIN))]
        inverse = np.empty_like(order)
        inverse[order] = np.arange(order.size)
        r, rho, total, vol, grad, hess, dvol, iters, res, tol = (a[inverse] for a in out)
        flat = [a[inverse] for a in flat]
        if self.inner == "relaxed" and np.any(res > 10 * tol):
            i = int(np.argmax(res / tol))
            raise ConvergenceError(
                f"inner-node equilibrium not reached after {self.max_iter} Newton steps at h = {flat[0][i]:.6g} m, "
                f"P = {flat[3][i] / a_p:.6g} Pa: residual {res[i]:.3g} N (tolerance {tol[i]:.3g} N); "
                "the pressure may admit no equilibrium"
            )
        return (r.reshape(shape), rho.reshape(shape), total.reshape(shape), vol.reshape(shape),
                grad.reshape(shape + (3,)), hess.reshape(shape + (3, 3)), dvol.reshape(shape + (3,)),
                int(iters.max(initial=0)))

    def inner_radii(self, h, P):
        """Inner radii (r, rho) at layer height h and pressure P (relaxed or prescribed)."""
        h, P = np.broadcast_arrays(np.asarray(h, float), np.asarray(P, float))
        r, rho, *_ , iters = self._solve(h, P)
        return r, rho, iters

    def axial(self, eps, P=0.0) -> AxialState:
        """Axial equilibrium at strains ``eps`` and gauge pressures ``P`` (Pa), broadcast."""
        eps = self.check_strain(eps)
        P = self.check_pressure(P)
        eps, P = np.broadcast_arrays(eps, P)
        d = self.design
        h = d.h0 * (1.0 + eps)
        r, rho, total, vol, g, H, dV, iters = self._solve(h, P)
        if self.inner == "relaxed":
            # envelope theorem: dPi*/dh = Pi_h; second derivative by the Schur complement
            Hqq, Hqh = H[..., 1:, 1:], H[..., 1:, 0]
            dq_dh = -np.linalg.solve(Hqq, Hqh[..., None])[..., 0]
            d2Pi = H[..., 0, 0] + np.einsum("...i,...i->...", Hqh, dq_dh)
            area = d.pressure_area_scale * (dV[..., 0] + np.einsum("...i,...i->...", dV[..., 1:], dq_dh))
            dPi = g[..., 0]
        else:
            dr, drho = self._path_slope(h)
            t = np.stack([np.ones_like(h), dr, drho], -1)
            c2 = np.stack([np.zeros_like(h), *self._path_curvature(h)], -1)
            d2Pi = np.einsum("...i,...ij,...j->...", t, H, t) + np.einsum("...i,...i->...", g, c2)
            area = d.pressure_area_scale * np.einsum("...i,...i->...", dV, t)
            dPi = np.einsum("...i,...i->...", g, t)
        return AxialState(
            strain=eps,
            pressure=P,
            force=-dPi,
            dforce_dl=-d2Pi / d.N,
            energy=d.N * total,
            volume=d.N * vol,
            area=area,
            r=r,
            rho=rho,
            iterations=iters,
        )

    def _path_slope(self, h):
        """d(r, rho)/dh of the prescribed path (analytic)."""
        d = self.design
        c, s = np.cos(np.pi / d.n), np.sin(np.pi / d.n)
        r, _ = self.geometry.prescribed_radii(h)
        root1 = np.sqrt(np.maximum(d.tri_height**2 - h**2 / 4, 0.0))
        dr = np.where(root1 > 0, -(h / 4) / np.where(root1 > 0, root1, 1.0), 0.0)
        root2 = np.sqrt(np.maximum(d.L_m**2 / 4 - (r * s) ** 2, 0.0))
        drho = dr * (c - np.where(root2 > 0, r * s * s / np.where(root2 > 0, root2, 1.0), 0.0))
        return dr, drho

    def _path_curvature(self, h):
        """d2(r, rho)/dh2 of the prescribed path (analytic)."""
        d = self.design
        c, s = np.cos(np.pi / d.n), np.sin(np.pi / d.n)
        r, _ = self.geometry.prescribed_radii(h)
        dr, _ = self._path_slope(h)
        root1 = np.sqrt(np.maximum(d.tri_height**2 - h**2 / 4, 0.0))
        safe1 = np.where(root1 > 0, root1, 1.0)
        d2r = np.where(root1 > 0, -0.25 / safe1 - (h / 4) ** 2 / safe1**3, 0.0)
        root2 = np.sqrt(np.maximum(d.L_m**2 / 4 - (r * s) ** 2, 0.0))
        safe2 = np.where(root2 > 0, root2, 1.0)
        # rho = r c + root2(r);  root2' = -r s^2/root2;  root2'' = -s^2/root2 - r^2 s^4/root2^3
        g1 = np.where(root2 > 0, -r * s * s / safe2, 0.0)
        g2 = np.where(root2 > 0, -s * s / safe2 - (r * s * s) ** 2 / safe2**3, 0.0)
        d2rho = d2r * (c + g1) + dr**2 * g2
        return d2r, d2rho

    def force(self, eps, P=0.0) -> np.ndarray:
        """F_A(eps, P) (N), eq. 9 as a derivative with respect to length; push positive."""
        return self.axial(eps, P).force

    # --- bending ----------------------------------------------------------------------
    def bend_geometry(self, h, psi):
        """Closed-form bending geometry of a layer of chord height h bent by psi (eqs. 13-15).

        Returns ``(delta_l, radius, s_layer)``: delta_l = R sin(psi/2), radius of
        curvature h / (2 sin(psi/2)), arc length s = h (psi/2)/sin(psi/2).
        """
        half = np.asarray(psi, float) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            radius = np.where(half == 0, np.inf, h / (2 * np.sin(half)))
        c = kernels.sinc_half_batch(np.ascontiguousarray(half, dtype=float).ravel())[0].reshape(half.shape)
        return self.design.ring_radius * np.sin(half), radius, h / c

    def phi_max(self, s) -> np.ndarray:
        """Largest bending angle of the whole OCM at backbone length s (rad): s / R.

        delta_l < h/2 (eq. 15 text) with h = (s/N) sin(psi/2)/(psi/2) reduces to a radius
        of curvature s/phi above the ring radius R: the inner side must not fold through.
        """
        return np.asarray(s, float) / self.design.ring_radius

    @cached_property
    def _mirror(self):
        """Mirror-pair mesh of the bent layer (pattern unrotated) and its reference."""
        mesh = self.geometry.mirror_mesh
        return mesh, reference(self.geometry.nodes(self.design.h0, *self.rest_radii), mesh)

    def _bend_args(self, beta: float) -> tuple:
        """Constant inputs of the compiled bending kernel at pattern rotation beta (cached):
        layout rotated by -beta, mesh (the mirror-pair mesh at beta = 0) and reference."""
        if beta not in self._bend_cache:
            mesh, ref = self._mirror if beta == 0.0 else (self.geometry.mesh, self.reference)
            unit, tau, kind = self.geometry._local
            c, sn = np.cos(beta), np.sin(beta)
            unit = np.ascontiguousarray(unit[:, :2] @ np.array([[c, sn], [-sn, c]]))
            d = self.design
            self._bend_cache[beta] = (unit, tau, kind.astype(np.int64), d.ring_radius, mesh.bars, mesh.hinges,
                                      mesh.tets, mesh.bar_weight, mesh.hinge_weight, mesh.tet_weight,
                                      ref.bar_length, ref.hinge_angle, ref.volume, d.k_b_N_per_m, d.k_h_N)
        return self._bend_cache[beta]

    def _bent(self, phi, s, P, beta: float, order: int):
        """Bent states at constant backbone length s (m): checked inputs, then per state
        (phi, s, h, total, V, dPi/dpsi, d2Pi/dpsi2, V(0)) of one layer, arrays of the broadcast shape."""
        phi = _check_finite("bending angle phi", phi)
        s = _check_finite("backbone length s", s)
        d = self.design
        eps0 = self.check_strain(s / d.l0_m - 1.0)
        P = self.check_pressure(P)
        phi, s, eps0, P = np.broadcast_arrays(phi, s, eps0, P)
        pmax = self.phi_max(s)
        bad = (phi < 0) | (phi >= pmax)
        if np.any(bad):
            i = np.flatnonzero(bad.ravel())[0]
            raise RangeError(
                f"bending angle {phi.ravel()[i]:.6g} rad outside [0, {pmax.ravel()[i]:.6g}) at backbone length "
                f"{s.ravel()[i]:.6g} m (strain {eps0.ravel()[i]:.6g}): delta_l = R sin(phi/2N) must stay below "
                f"h/2 (eq. 15 text), i.e. phi < s/R"
            )
        # the unbent equilibrium, once per distinct (s, P)
        key = np.stack([s.ravel() / d.N, P.ravel().astype(float)], 1)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        r, rho, _, V0, *_ = self._solve(uniq[:, 0], uniq[:, 1])
        inv = inv.ravel()
        states = [np.ascontiguousarray(x, dtype=float)
                  for x in (key[:, 0], phi.ravel() / d.N, r[inv], rho[inv], key[:, 1] * d.pressure_area_scale)]
        const = self._bend_args(beta)

        def part(a, b):
            return kernels.bend_batch(*(x[a:b] for x in states), *const, order)

        out = [np.concatenate(z) for z in zip(*threads.map_parts(part, phi.size, PARALLEL_MIN // 4))]
        return (phi, s) + tuple(a.reshape(phi.shape) for a in out) + (V0[inv].reshape(phi.shape),)

    def bend(self, phi, s, P=0.0, beta: float = 0.0) -> BendState:
        """Bending by angle ``phi`` (rad) at constant backbone length ``s`` (m), gauge pressure ``P`` (Pa):
        the whole state of F_B(phi, s) (eq. 21), in the order of :meth:`moment` (docs/model.md
        "Argument order": bend quantity, backbone length, pressure).

        The inner radii stay at the axial equilibrium of the unbent state (s, P) (the
        paper's "same geometric constraints as in the axial kinematics"); the moment is
        M = dPi/dphi at fixed s (eqs. 20-21), differentiated along the bending path
        (the chord height h(phi) at fixed s). ``beta`` rotates the pattern relative to
        the bending direction (0: corner node a1_0 on the inner side; then the bending
        plane is a mirror plane and one element of each mirror pair is evaluated).
        """
        d = self.design
        phi, s, h, total, V, dPi, d2Pi, V0 = self._bent(phi, s, P, beta, 2)
        psi = phi / d.N
        dl, radius, _ = self.bend_geometry(h, psi)
        return BendState(
            phi=phi,
            s=s,
            h=h,
            delta_l=dl,
            radius=radius,
            moment=dPi,
            dmoment_dphi=d2Pi / d.N,
            volume_change=d.N * (V - V0),
            energy=d.N * total,
        )

    def moment(self, phi, s, P=0.0) -> np.ndarray:
        """F_B(phi, s) (N m), eq. 21: the moment at bending angle phi (rad), backbone length s (m) and
        gauge pressure P (Pa); ``bend(phi, s, P).moment`` (the gradient only: cheaper than :meth:`bend`)."""
        return self._bent(phi, s, P, 0.0, 1)[5]


def surface(act: Actuator, phi=0.0, s=None, P=0.0):
    """Points (m) and outward facets of the whole N-layer cylinder bent by phi (rad) at constant
    backbone length s (m; default the rest length l0): each layer is the same bent layer, placed along the arc."""
    d = act.design
    s = d.l0_m if s is None else s
    st = act.bend(phi, s, P)
    r, rho, _ = act.inner_radii(s / d.N, P)
    psi = phi / d.N
    g = act.geometry
    X = g.nodes(st.h, r, rho, psi)[: 4 * d.n]
    c, s = np.cos(psi), np.sin(psi)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    top = g.nodes(st.h, r, rho, psi)[4 * d.n + 1]
    points, facets = [], []
    R, p = np.eye(3), np.zeros(3)
    for k in range(d.N):
        points.append(X @ R.T + p)
        facets.append(g.facets + 4 * d.n * k)
        p, R = p + R @ top, R @ rot
    return np.vstack(points), np.vstack(facets)


def info(act: Actuator) -> dict:
    """What follows from a design (the `ocm actuator info --json` object): SI values, each key with
    its unit; ``blocked_force_N`` is keyed by the gauge pressure in Pa ("10000", "20000", "30000")."""
    d = act.design
    rest = act.axial(0.0, np.array([0.0, 1e4, 2e4, 3e4]))
    g = act.geometry
    return {
        "design": d.model_dump(),
        "h0_m": d.h0,
        "h_max_m": d.h_max,
        "eps_star": d.eps_star,
        "flat_foldable": d.flat_foldable,
        "ring_radius_m": d.ring_radius,
        "rest_inner_radii_m": {"r": act.rest_radii[0], "rho": act.rest_radii[1]},
        "rest_volume_m3": float(rest.volume[0]),
        "effective_area_m2": float(rest.area[0]),
        "axial_stiffness_at_rest_N_per_m": float(-rest.dforce_dl[0]),
        "blocked_force_N": {str(int(p)): float(f) for p, f in zip(rest.pressure[1:], rest.force[1:])},
        "phi_max_at_rest_rad": float(act.phi_max(d.l0_m)),
        "n_nodes": g.mesh.n_nodes,
        "n_bars": len(g.bars),
        "n_hinges": len(g.hinges),
        "n_facets": len(g.facets),
        "inner": act.inner,
    }
