"""External force estimation from measured lengths and pressures through the model (eqs. 22-23).

Each column's OCMs carry the axial force ``F_A(eps_i, P_i)`` (eq. 23) at the strain the Hall
sensors measure (the column's mean strain) and the pressure the regulator reports. The
manipulator statics (eqs. 27-31) at the measured configuration give the column forces as an
affine function of an unknown tool force ``w`` along gravity (payload weight, gripped object,
a hanging weight): ``F_i(w) = a_i + b_i w``, since every load enters the equilibrium linearly.
The estimate is the least-squares ``w`` over the three columns (one unknown, three equations;
the residual says how well a vertical tool force explains the measured forces)::

    w_hat = sum_i b_i (F_A(eps_i, P_i) - a_i) / sum_i b_i^2

:class:`ForceEstimator` filters it with a first-order low-pass (``tau_s``) for the feed-forward;
in the loop it keeps ``a, b`` from the last configuration where it computed them until the
configuration has moved by more than ``relinearise`` (m, rad, rad): the statics cost a
millisecond, the force map a few microseconds. Like a force sensor it can be tared: with
``tare = (t_from, t_to, known_N)`` it averages the raw estimate between those times (s after
its first measurement) while the tool carries a known load and from then on subtracts the
offset; the model's force error (paper: 0.77 N per OCM) and the hysteresis band otherwise
bias the estimate by a good part of a newton.
"""

from __future__ import annotations

import math

import numpy as np

from ocm.errors import DesignError


def force_coefficients(model, su, payload_kg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(a, b), each (..., 3) N and N/N: the mean column forces at configuration ``su`` (..., 3)
    are ``a + b w`` for a tool force ``w`` (N) along gravity (eqs. 27-31)."""
    su = np.asarray(su, dtype=float)
    both = np.stack([su, su], axis=-2)  # w = 0 and w = 1 N
    f = np.stack([np.zeros(3), model.down], axis=0)
    F = model.column_forces(both, payload_kg, np.broadcast_to(f, both.shape)).mean(axis=-2)  # (..., 2, 3)
    return F[..., 0, :], F[..., 1, :] - F[..., 0, :]


def fit_tool_force(measured, a, b) -> tuple[np.ndarray, np.ndarray]:
    """(w_hat, residual RMS) of ``measured = a + b w`` over the three columns (least squares)."""
    w = np.sum(b * (measured - a), axis=-1) / np.sum(b * b, axis=-1)
    r = measured - a - w[..., None] * b
    return w, np.sqrt(np.mean(r * r, axis=-1))


def tool_force(model, lengths, pressures, payload_kg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(w_hat (...,) N, residual RMS (...,) N): tool force along gravity beyond ``payload_kg``
    from column lengths (..., 3) (m) and pressures (..., 3) (Pa), see the module docstring."""
    lengths = np.asarray(lengths, dtype=float)
    measured = model.ocm_force(model.ocm_strain(lengths), np.asarray(pressures, dtype=float))  # eq. 23
    a, b = force_coefficients(model, lengths @ model.segment.su_matrix().T, payload_kg)
    return fit_tool_force(measured, a, b)


class ForceEstimator:
    """Filtered tool-force estimate for a control loop: ``update(m, estimate)`` returns the
    low-passed ``w_hat`` (N) from the estimate's lengths and the measured pressures (held when
    the plant reports none). ``tau_s``: filter time constant (s); ``dt_s``: period (s);
    ``initial_N``: the value before the first update."""

    def __init__(self, model, payload_kg: float, dt_s: float, tau_s: float = 0.3, initial_N: float = 0.0,
                 relinearise=(1e-3, 0.01, 0.01), tare=None):
        if not (tau_s >= 0 and dt_s > 0 and math.isfinite(tau_s)):
            raise DesignError(f"force estimator: need tau_s >= 0 and dt_s > 0, got {tau_s!r}, {dt_s!r}")
        if tare is not None and not (len(tare) == 3 and 0 <= tare[0] < tare[1]):
            raise DesignError(f"force estimator: tare = {tare!r} must be (t_from, t_to, known_N) with t_from < t_to")
        self.model, self.payload_kg, self.alpha = model, float(payload_kg), dt_s / (tau_s + dt_s)
        self.initial, self.tol = float(initial_N), np.asarray(relinearise, dtype=float)
        self.tare = tare
        self.reset()

    def reset(self) -> None:
        self.w = self.initial
        self._su, self._ab = None, None
        self._t0, self._tare_sum, self._tare_n, self.offset = None, 0.0, 0, 0.0

    def update(self, m, estimate) -> float:
        if m.pressure_Pa is None:
            return self.w
        lengths = np.asarray(estimate.lengths)
        su = lengths @ self.model.segment.su_matrix().T
        if self._su is None or np.any(np.abs(su - self._su) > self.tol):
            self._su, self._ab = su, force_coefficients(self.model, su, self.payload_kg)
        measured = self.model.ocm_force(self.model.ocm_strain(lengths), np.asarray(m.pressure_Pa, dtype=float))
        w = float(fit_tool_force(measured, *self._ab)[0])
        self._t0 = m.t if self._t0 is None else self._t0
        if self.tare is not None:
            t = m.t - self._t0
            if self.tare[0] <= t <= self.tare[1]:
                self._tare_sum, self._tare_n = self._tare_sum + w, self._tare_n + 1
                self.offset = self.tare[2] - self._tare_sum / self._tare_n
            if t <= self.tare[1]:
                return self.w  # the known load until the tare is complete
        self.w += self.alpha * (w + self.offset - self.w)
        return self.w
