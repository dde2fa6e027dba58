"""Fitting the stiffness coefficients k_b, k_h (paper Table 1) to measured curves.

Axial data: force-strain curves at several pressures, each measured while loading and
unloading; bending data: moment-angle curves at several initial strains (and
pressures). The fit follows the paper's evaluation (eqs. 37-39):

1. Pair loading and unloading samples at matching abscissae: per curve (one pressure;
   one initial strain and pressure for bending) the unloading branch is interpolated
   linearly onto the loading abscissae inside the range both branches cover.
2. Hysteresis (eq. 37) of the pairs and their mean curve (eq. 38), the target of the fit.
3. Robust least squares (``scipy.optimize.least_squares``, loss ``soft_l1``) of the
   model's force (moment) against the mean curve over log k_b, log k_h (and, for the
   axial fit, optionally log of a pressure-area scale ``a`` multiplying the pressure
   part of the force: F = F(eps, 0) + a [F(eps, P) - F(eps, 0)]). The residual scale
   of the loss is 1.4826 MAD of a first plain least-squares pass.
4. 95 % confidence intervals from the Jacobian at the optimum: cov = (J^T J)^-1 s^2 with
   s^2 = sum r^2 / (m - p), Student t quantile; in log space, so the intervals are
   positive and asymmetric in k.
5. The force error (eq. 39) of the model against the mean curve before (the given
   design) and after the fit.

The forward model is :class:`ocm.actuator.Actuator` (relaxed inner nodes by default);
its Jacobian is taken by forward differences (one model evaluation per parameter).
CSV formats: the README, "Measured data: CSV formats".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from ocm.design import Design, design_to_toml
from ocm.errors import DataError, DesignError, RangeError
from ocm.metrics import ForceError, HysteresisError, force_error, hysteresis_error, mean_curve

__all__ = [
    "FitResult",
    "Curve",
    "fit_axial",
    "fit_bending",
    "fit_axial_file",
    "fit_bending_file",
    "read_axial",
    "read_bending",
    "pair_curves",
    "AXIAL_COLUMNS",
    "synthetic_axial",
    "synthetic_bending",
    "write_csv",
    "BENDING_COLUMNS",
]

AXIAL_COLUMNS = {"strain": "axial strain l/l0 - 1", "pressure_Pa": "gauge pressure"}
AXIAL_FORCE = {
    "force_N": "axial force F_A, push positive (rows tagged by a direction column)",
    "force_loading_N": "force on the loading branch",
    "force_unloading_N": "force on the unloading branch at the same strain",
}
BENDING_COLUMNS = {"strain0": "initial strain s/l0 - 1 of the bent actuator", "phi_rad": "bending angle"}
BENDING_MOMENT = {
    "moment_Nm": "bending moment (rows tagged by a direction column)",
    "moment_loading_Nm": "moment on the loading branch",
    "moment_unloading_Nm": "moment on the unloading branch at the same angle",
}
_PARAM_UNITS = {"k_b_N_per_m": "N/m", "k_h_N": "N", "area_scale": ""}


# ------------------------------------------------------------------------- data
@dataclass(frozen=True)
class Curve:
    """One measured curve after pairing: abscissa (strain or angle), its group values,
    the loading and unloading ordinates at the same abscissae (equal if no direction)."""

    x: np.ndarray
    group: dict[str, float]
    loading: np.ndarray
    unloading: np.ndarray
    paired: bool

    @property
    def mean(self) -> np.ndarray:
        return mean_curve(self.loading, self.unloading)


def _clusters(v: np.ndarray, tol: float) -> np.ndarray:
    """Labels of values grouped when closer than ``tol`` to their sorted neighbour."""
    order = np.argsort(v, kind="stable")
    labels = np.empty(v.size, dtype=int)
    lab = 0
    for k, i in enumerate(order):
        if k and v[i] - v[order[k - 1]] > tol:
            lab += 1
        labels[i] = lab
    return labels


def pair_curves(
    x: np.ndarray,
    y: np.ndarray,
    groups: Mapping[str, np.ndarray],
    loading: np.ndarray | None,
    tolerances: Mapping[str, float],
    what: str = "force",
    xname: str = "strain",
) -> list[Curve]:
    """Split rows into curves (clustered group values) and pair loading/unloading.

    ``loading`` is the boolean direction per row (None: no direction, the curve is its
    own mean). Unloading values are interpolated linearly onto the loading abscissae
    that lie inside the range of both branches.
    """
    keys = list(groups)
    labels = np.zeros(x.size, dtype=int)
    for k in keys:
        lab = _clusters(groups[k], tolerances[k])
        labels = labels * (lab.max() + 1) + lab
    curves = []
    for lab in np.unique(labels):
        rows = labels == lab
        gv = {k: float(np.mean(groups[k][rows])) for k in keys}
        where = ", ".join(f"{k} = {v:.6g}" for k, v in gv.items())
        if loading is None:
            o = np.argsort(x[rows])
            curves.append(Curve(x[rows][o], gv, y[rows][o], y[rows][o], False))
            continue
        up, dn = rows & loading, rows & ~loading
        if up.sum() < 2 or dn.sum() < 2:
            raise DataError(
                f"{what} curve at {where}: needs at least 2 loading and 2 unloading rows, found "
                f"{int(up.sum())} loading and {int(dn.sum())} unloading"
            )
        xu, yu = x[up], y[up]
        xd, yd = x[dn], y[dn]
        od = np.argsort(xd)
        xd, yd = xd[od], yd[od]
        if np.any(np.diff(xd) == 0):
            raise DataError(f"{what} curve at {where}: repeated {xname} values on the unloading branch")
        lo, hi = max(xu.min(), xd.min()), min(xu.max(), xd.max())
        keep = (xu >= lo) & (xu <= hi)
        if keep.sum() < 2:
            raise DataError(
                f"{what} curve at {where}: the loading and unloading branches overlap in fewer than 2 "
                f"loading samples ({xname} range {lo:.6g}..{hi:.6g})"
            )
        ou = np.argsort(xu[keep])
        xk, yk = xu[keep][ou], yu[keep][ou]
        curves.append(Curve(xk, gv, yk, np.interp(xk, xd, yd), True))
    return curves


def _read(path, required, ordinate: dict[str, str], optional=None) -> dict[str, np.ndarray]:
    from ocm.datafiles import read_table

    t = read_table(path, required, {**ordinate, **(optional or {})})
    names = list(ordinate)
    single, up, dn = names
    if single in t and (up in t or dn in t):
        raise DataError(f"{path}: give either '{single}' (with a direction column) or '{up}' and '{dn}', not both")
    if single not in t:
        if up in t and dn in t:
            return t
        have = [n for n in (up, dn) if n in t]
        raise DataError(
            f"{path}: missing the {single.split('_')[0]} column: expected '{single}' (rows tagged loading/unloading "
            f"in a 'direction' column, or untagged) or both '{up}' and '{dn}'"
            + (f" (found only '{have[0]}')" if have else "")
        )
    return t


def read_axial(path) -> dict[str, np.ndarray]:
    """Read an axial CSV (the README, "Measured data: CSV formats") into arrays; DataError on bad files."""
    return _read(path, AXIAL_COLUMNS, AXIAL_FORCE)


def read_bending(path) -> dict[str, np.ndarray]:
    """Read a bending CSV (the README, "Measured data: CSV formats") into arrays; DataError on bad files."""
    return _read(path, BENDING_COLUMNS, BENDING_MOMENT, {"pressure_Pa": "gauge pressure (default 0)"})


def _columns(data: Mapping[str, Any], single: str, up: str, dn: str):
    """(y, loading) from either a single column (+ optional 'loading') or two columns."""
    if single in data:
        y = np.asarray(data[single], float)
        loading = data.get("loading")
        return y, None if loading is None else np.asarray(loading, bool), None
    if up in data and dn in data:
        return np.asarray(data[up], float), None, np.asarray(data[dn], float)
    raise DataError(f"data: needs '{single}' or both '{up}' and '{dn}'; got keys {sorted(data)}")


def _check_finite(arrs: dict[str, np.ndarray], n: int) -> None:
    for k, a in arrs.items():
        if a.shape != (n,):
            raise DataError(f"data column {k!r} has shape {a.shape}, expected ({n},)")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            rows = (bad[:5] + 1).tolist()
            raise DataError(f"data column {k!r}: {bad.size} non-finite value(s), first at data row(s) {rows}")


# ------------------------------------------------------------------------- result
@dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`fit_axial` / :func:`fit_bending` (SI units)."""

    kind: str  # "axial" or "bending"
    parameters: dict[str, float]
    initial: dict[str, float]
    stderr_rel: dict[str, float]  # standard error of log(parameter)
    ci95: dict[str, tuple[float, float]]
    design: Design
    hysteresis: HysteresisError | None  # eq. 37 of the data (None: no direction given)
    error_before: ForceError  # eq. 39, initial design vs mean curve
    error_after: ForceError  # eq. 39, fitted model vs mean curve
    curves: list[Curve]
    residuals: np.ndarray  # model - mean curve at the optimum (N or N m)
    success: bool
    message: str
    nfev: int
    seconds: float
    unit: str = "N"
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n_points(self) -> int:
        return int(self.residuals.size)

    def summary(self) -> str:
        u = self.unit
        lines = [f"{self.kind} fit of {self.n_points} mean-curve points on {len(self.curves)} curve(s) "
                 f"({self.nfev} model evaluations, {self.seconds:.1f} s): {self.message}"]
        for k, v in self.parameters.items():
            lo, hi = self.ci95[k]
            unit = _PARAM_UNITS.get(k, "")
            lines.append(f"  {k:12s} = {v:.6g} {unit}   (initial {self.initial[k]:.6g}; 95 % CI "
                         f"{lo:.6g} .. {hi:.6g}, +-{100 * self.stderr_rel[k]:.2g} % s.e.)")
        if self.hysteresis is not None:
            lines.append(f"  hysteresis (eq. 37): {self.hysteresis.mean_percent:.2f} % "
                         f"(mean |F+ - F-| = {self.hysteresis.mean_abs:.4g} {u})")
        else:
            lines.append("  hysteresis (eq. 37): not available (no loading/unloading direction in the data)")
        for name, e in (("before", self.error_before), ("after", self.error_after)):
            lines.append(f"  force error (eq. 39) {name:6s}: {e.mean_percent:.2f} % (mean |model - mean curve| "
                         f"= {e.mean_abs:.4g} {u}; {e.n_excluded} point(s) below the 5 % floor left out of the %)")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        d = {
            "kind": self.kind,
            "parameters": dict(self.parameters),
            "initial": dict(self.initial),
            "ci95": {k: list(v) for k, v in self.ci95.items()},
            "stderr_rel": dict(self.stderr_rel),
            "n_points": self.n_points,
            "n_curves": len(self.curves),
            "error_before_percent": _nan_to_none(self.error_before.mean_percent),
            "error_before_abs": self.error_before.mean_abs,
            "error_after_percent": _nan_to_none(self.error_after.mean_percent),
            "error_after_abs": self.error_after.mean_abs,
            "unit": self.unit,
            "success": bool(self.success),
            "message": self.message,
        }
        if self.hysteresis is not None:
            d["hysteresis_percent"] = self.hysteresis.mean_percent
            d["hysteresis_abs"] = self.hysteresis.mean_abs
        d.update(self.extra)
        return d

    def to_toml(self) -> str:
        """The fitted design as a [design] table (loadable by ocm.design.load_design) and a [fit] table."""
        import tomli_w

        return design_to_toml(self.design) + "\n" + tomli_w.dumps({"fit": self.to_dict()})


def _fitted_name(name: str) -> str:
    return name if name.endswith("-fit") else f"{name}-fit"


def _nan_to_none(v: float):
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else v


# ------------------------------------------------------------------------- fitting
def _robust_fit(residual_fn, n_params: int, loss: str, max_nfev: int):
    """Two-pass least squares in log-parameter space (plain, then robust)."""
    from scipy.optimize import least_squares

    calls = [0]

    def fun(x):
        calls[0] += 1
        return residual_fn(x)

    def jac(x):
        h = 1e-6
        r0 = fun(x)
        J = np.empty((r0.size, n_params))
        for k in range(n_params):
            xk = x.copy()
            xk[k] += h
            J[:, k] = (fun(xk) - r0) / h
        return J

    x0 = np.zeros(n_params)
    first = least_squares(fun, x0, jac=jac, method="trf", x_scale=np.ones(n_params), max_nfev=max_nfev)
    x = first.x
    res = first
    if loss != "linear":
        r = first.fun
        f_scale = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 1e-9 * max(1.0, float(np.abs(r).max())))
        res = least_squares(fun, x, jac=jac, method="trf", loss=loss, f_scale=f_scale,
                            x_scale=np.ones(n_params), max_nfev=max_nfev)
        x = res.x
    r = fun(x)
    J = jac(x)
    m = r.size
    dof = max(m - n_params, 1)
    s2 = float(r @ r) / dof
    try:
        cov = np.linalg.inv(J.T @ J) * s2
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        se = np.full(n_params, np.inf)
    from scipy.stats import t as student

    q = float(student.ppf(0.975, dof))
    return x, r, se, q, res, calls[0]


@dataclass(frozen=True)
class _Problem:
    """One fit as the shared skeleton (:func:`_solve`) needs it: the paired curves and their mean (the
    target), and the model's ordinates at the target's points as a function of log-parameter offsets
    ``x`` (parameter = initial * exp(x); the first two are always k_b, k_h)."""

    kind: str  # "axial" or "bending"
    names: list[str]
    initial: list[float]
    curves: list[Curve]
    target: np.ndarray
    model: Callable[[np.ndarray], np.ndarray]
    unit: str
    extra: dict[str, Any] = field(default_factory=dict)


def _solve(problem: _Problem, design: Design, loss: str, max_nfev: int, t0: float) -> FitResult:
    """The fit both kinds share: robust least squares of the model against the mean curve
    (:func:`_robust_fit`), the fitted design, confidence intervals, eq. 37 and eq. 39 before and after."""
    import time

    names, initial, target = problem.names, problem.initial, problem.target
    x, r, se, q, res, nfev = _robust_fit(lambda v: problem.model(v) - target, len(names), loss, max_nfev)
    params = {n: float(s * math.exp(v)) for n, s, v in zip(names, initial, x)}
    new = design.replace(k_b_N_per_m=params["k_b_N_per_m"], k_h_N=params["k_h_N"], name=_fitted_name(design.name))
    paired = [c for c in problem.curves if c.paired]
    hyst = None
    if paired:
        hyst = hysteresis_error(np.concatenate([c.loading for c in paired]),
                                np.concatenate([c.unloading for c in paired]))
    return FitResult(
        kind=problem.kind,
        parameters=params,
        initial={n: float(s) for n, s in zip(names, initial)},
        stderr_rel={n: float(e) for n, e in zip(names, se)},
        ci95={n: (float(params[n] * math.exp(-q * e)), float(params[n] * math.exp(q * e))) for n, e in zip(names, se)},
        design=new,
        hysteresis=hyst,
        error_before=force_error(problem.model(np.zeros(len(names))), target),
        error_after=force_error(r + target, target),
        curves=problem.curves,
        residuals=r,
        success=bool(res.success),
        message=str(res.message),
        nfev=nfev,
        seconds=time.perf_counter() - t0,
        unit=problem.unit,
        extra=problem.extra,
    )


def _measured_curves(x, y, y_dn, loading, groups, tols, what="force", xname="strain") -> list[Curve]:
    """:func:`pair_curves` of rows given either as one ordinate ``y`` with an optional direction
    ``loading`` or as loading ``y`` and unloading ``y_dn`` at the same abscissae."""
    if y_dn is None:
        return pair_curves(x, y, groups, loading, tols, what, xname)
    return pair_curves(np.concatenate([x, x]), np.concatenate([y, y_dn]),
                       {k: np.concatenate([v, v]) for k, v in groups.items()},
                       np.concatenate([np.ones(x.size, bool), np.zeros(x.size, bool)]), tols, what, xname)


def _stiffness(design: Design, x, inner: str):
    """The actuator model of ``design`` with k_b, k_h scaled by exp(x[0]), exp(x[1])."""
    from ocm.actuator import Actuator

    return Actuator(design.replace(k_b_N_per_m=design.k_b_N_per_m * math.exp(x[0]),
                                   k_h_N=design.k_h_N * math.exp(x[1])), inner=inner)


def _check_kind(loss: str, inner: str) -> None:
    from ocm.calibration.hall import ROBUST_LOSSES

    if loss not in ROBUST_LOSSES:
        raise DesignError(f"loss must be one of {ROBUST_LOSSES}, got {loss!r}")
    if inner not in ("relaxed", "prescribed"):
        raise DesignError(f"inner must be 'relaxed' or 'prescribed', got {inner!r}")


def fit_axial(
    data: Mapping[str, Any] | str | Path,
    design: Design,
    fit_area_scale: bool = False,
    *,
    inner: str = "relaxed",
    loss: str = "soft_l1",
    pressure_tol_Pa: float | None = None,
    max_nfev: int = 40,
) -> FitResult:
    """Fit k_b, k_h (and optionally a pressure-area scale) to axial force data.

    ``data``: a CSV path (the README, "Measured data: CSV formats") or a mapping with ``strain``,
    ``pressure_Pa`` and either ``force_N`` (+ optional boolean ``loading``) or
    ``force_loading_N`` and ``force_unloading_N``. Rows are grouped into curves by
    pressure (values closer than ``pressure_tol_Pa``, default max(200 Pa, 2 % of the
    pressure range), belong to one curve).
    """
    import time

    _check_kind(loss, inner)
    if isinstance(data, (str, Path)):
        data = read_axial(data)
    t0 = time.perf_counter()
    eps = np.asarray(data.get("strain"), float) if "strain" in data else None
    P = np.asarray(data.get("pressure_Pa"), float) if "pressure_Pa" in data else None
    if eps is None or P is None:
        raise DataError(f"axial data needs 'strain' and 'pressure_Pa'; got keys {sorted(data)}")
    y, loading, y_dn = _columns(data, "force_N", "force_loading_N", "force_unloading_N")
    cols = {"strain": eps, "pressure_Pa": P, "force": y}
    if y_dn is not None:
        cols["force_unloading_N"] = y_dn
    _check_finite(cols, eps.size)
    if eps.size < 3:
        raise DataError(f"axial data: {eps.size} row(s) are too few to fit 2-3 parameters")
    bad = np.flatnonzero((eps <= -1.0) | (eps > design.eps_star))
    if bad.size:
        raise DataError(f"axial data: strain outside the geometric range (-1, {design.eps_star:.6g}] at row(s) "
                        f"{bad[:5].tolist()} (e.g. {eps[bad[0]]:.6g}); is the column a strain (l/l0 - 1)?")
    span = float(P.max() - P.min())
    tol = pressure_tol_Pa if pressure_tol_Pa is not None else max(200.0, 0.02 * span)
    curves = _measured_curves(eps, y, y_dn, loading, {"pressure_Pa": P}, {"pressure_Pa": tol})
    x = np.concatenate([c.x for c in curves])
    p = np.concatenate([np.full(c.x.size, c.group["pressure_Pa"]) for c in curves])
    if design.k_h_N == 0:
        raise DesignError("fit_axial: the initial design has k_h_N = 0; start from a positive k_h")

    def model(xv):
        act = _stiffness(design, xv, inner)
        if fit_area_scale:
            f0 = act.force(x, 0.0)
            return f0 + math.exp(xv[2]) * (act.force(x, p) - f0)
        return act.force(x, p)

    problem = _Problem(
        "axial", ["k_b_N_per_m", "k_h_N"] + (["area_scale"] if fit_area_scale else []),
        [design.k_b_N_per_m, design.k_h_N] + ([1.0] if fit_area_scale else []), curves,
        np.concatenate([c.mean for c in curves]), model, "N",
        {"area_scale_definition": "F = F(eps, 0) + a (F(eps, P) - F(eps, 0))"} if fit_area_scale else {})
    return _solve(problem, design, loss, max_nfev, t0)


def fit_bending(
    data: Mapping[str, Any] | str | Path,
    design: Design,
    *,
    inner: str = "relaxed",
    loss: str = "soft_l1",
    strain_tol: float = 0.01,
    pressure_tol_Pa: float = 200.0,
    max_nfev: int = 40,
) -> FitResult:
    """Fit k_b, k_h to moment-angle data at several initial strains (and pressures).

    ``data``: a CSV path or a mapping with ``strain0``, ``phi_rad``, optional
    ``pressure_Pa`` (default 0) and either ``moment_Nm`` (+ optional ``loading``) or
    ``moment_loading_Nm`` and ``moment_unloading_Nm``. Curves are grouped by initial
    strain (within ``strain_tol``) and pressure (within ``pressure_tol_Pa``). Negative
    angles bend the other way: M(-phi) = -M(phi).
    """
    import time

    _check_kind(loss, inner)
    if isinstance(data, (str, Path)):
        data = read_bending(data)
    t0 = time.perf_counter()
    if "strain0" not in data or "phi_rad" not in data:
        raise DataError(f"bending data needs 'strain0' and 'phi_rad'; got keys {sorted(data)}")
    e0 = np.asarray(data["strain0"], float)
    phi = np.asarray(data["phi_rad"], float)
    P = np.asarray(data["pressure_Pa"], float) if "pressure_Pa" in data else np.zeros(e0.size)
    y, loading, y_dn = _columns(data, "moment_Nm", "moment_loading_Nm", "moment_unloading_Nm")
    cols = {"strain0": e0, "phi_rad": phi, "pressure_Pa": P, "moment": y}
    if y_dn is not None:
        cols["moment_unloading_Nm"] = y_dn
    _check_finite(cols, e0.size)
    if e0.size < 3:
        raise DataError(f"bending data: {e0.size} row(s) are too few to fit 2 parameters")
    bad = np.flatnonzero((e0 <= -1.0) | (e0 > design.eps_star))
    if bad.size:
        rows = (bad[:5] + 1).tolist()
        raise DataError(f"bending data: strain0 outside (-1, {design.eps_star:.6g}] at data row(s) {rows}")
    pmax = design.l0_m * (1 + e0) / design.ring_radius
    bad = np.flatnonzero(np.abs(phi) >= pmax)
    if bad.size:
        raise DataError(
            f"bending data: |phi| reaches phi_max = s/R at data row(s) {(bad[:5] + 1).tolist()} "
            f"(e.g. phi = {phi[bad[0]]:.6g} "
            f"rad at strain0 = {e0[bad[0]]:.6g}, phi_max = {pmax[bad[0]]:.6g} rad); is the column in radians?"
        )
    curves = _measured_curves(phi, y, y_dn, loading, {"strain0": e0, "pressure_Pa": P},
                              {"strain0": strain_tol, "pressure_Pa": pressure_tol_Pa}, "moment", "phi")
    x = np.concatenate([c.x for c in curves])
    ee = np.concatenate([np.full(c.x.size, c.group["strain0"]) for c in curves])
    pp = np.concatenate([np.full(c.x.size, c.group["pressure_Pa"]) for c in curves])
    if design.k_h_N == 0:
        raise DesignError("fit_bending: the initial design has k_h_N = 0; start from a positive k_h")
    sign = np.sign(x)

    def model(xv):
        return sign * _stiffness(design, xv, inner).bend(np.abs(x), design.l0_m * (1 + ee), pp).moment

    problem = _Problem("bending", ["k_b_N_per_m", "k_h_N"], [design.k_b_N_per_m, design.k_h_N], curves,
                       np.concatenate([c.mean for c in curves]), model, "N m")
    try:
        return _solve(problem, design, loss, max_nfev, t0)
    except RangeError as exc:
        raise DataError(f"bending data outside the model's range: {exc}") from None


def fit_axial_file(path, design: Design, **kwargs) -> FitResult:
    """:func:`fit_axial` on a CSV file (the README, "Measured data: CSV formats")."""
    return fit_axial(read_axial(path), design, **kwargs)


def fit_bending_file(path, design: Design, **kwargs) -> FitResult:
    """:func:`fit_bending` on a CSV file (the README, "Measured data: CSV formats")."""
    return fit_bending(read_bending(path), design, **kwargs)


# ------------------------------------------------------------------------- synthetic data
def _loop(x: np.ndarray) -> np.ndarray:
    """Hysteresis loop shape on a branch: 0 at the turning points, mean 1."""
    u = (x - x.min()) / max(float(np.ptp(x)), 1e-300)
    b = np.sin(np.pi * u)
    return b / b.mean()


#: default sample points of the synthetic data sets: strains, and bending angles as fractions of phi_max
SYNTHETIC_STRAINS = tuple(np.linspace(-0.6, 1.5, 22))
SYNTHETIC_FRACTIONS = tuple(np.linspace(0.0, 0.8, 17))


def synthetic_axial(
    design: Design,
    strains=SYNTHETIC_STRAINS,
    pressures=(0.0, 10e3, 20e3, 30e3),
    noise: float = 0.02,
    hysteresis: float = 0.05,
    seed: int = 0,
    inner: str = "relaxed",
) -> dict[str, np.ndarray]:
    """Loading/unloading force curves from the model of ``design`` (its k_b, k_h).

    Per pressure: loading F+ = F + (h/2) b(eps), unloading F- = F - (h/2) b(eps), b a
    half-sine loop closing at the turning points with mean 1 and h = ``hysteresis`` *
    max|F| over all curves (so eq. 37 gives about ``hysteresis``); then multiplicative
    Gaussian noise of relative standard deviation ``noise`` plus an absolute floor of
    noise/10 * max|F|. Returns columns strain, pressure_Pa, force_N and loading.
    """
    from ocm.actuator import Actuator

    act = Actuator(design, inner=inner)
    rng = np.random.default_rng(seed)
    eps = np.asarray(strains, float)
    P = np.asarray(pressures, float)
    F = act.force(eps[None, :], P[:, None])
    scale = float(np.abs(F).max())
    rows: dict[str, list[np.ndarray]] = {"strain": [], "pressure_Pa": [], "force_N": [], "loading": []}
    for p, f in zip(P, F):
        b = _loop(eps)
        for sgn, order, up in ((1.0, np.arange(eps.size), True), (-1.0, np.arange(eps.size)[::-1], False)):
            y = f + sgn * 0.5 * hysteresis * scale * b
            y = y * (1 + noise * rng.standard_normal(y.size)) + 0.1 * noise * scale * rng.standard_normal(y.size)
            rows["strain"].append(eps[order])
            rows["pressure_Pa"].append(np.full(eps.size, p))
            rows["force_N"].append(y[order])
            rows["loading"].append(np.full(eps.size, up))
    return {k: np.concatenate(v) for k, v in rows.items()}


def synthetic_bending(
    design: Design,
    strains0=(-0.3, 0.0, 0.3),
    fractions=SYNTHETIC_FRACTIONS,
    pressures=(0.0,),
    noise: float = 0.02,
    hysteresis: float = 0.05,
    seed: int = 0,
    inner: str = "relaxed",
) -> dict[str, np.ndarray]:
    """Loading/unloading moment-angle curves (phi = fraction * s/R) from the model of
    ``design``; hysteresis and noise as in :func:`synthetic_axial`. Returns columns
    strain0, pressure_Pa, phi_rad, moment_Nm and loading."""
    from ocm.actuator import Actuator

    act = Actuator(design, inner=inner)
    rng = np.random.default_rng(seed)
    cases = [(e, p) for p in pressures for e in strains0]
    curves = []
    for e, p in cases:
        phi = np.asarray(fractions, float) * design.l0_m * (1 + e) / design.ring_radius
        curves.append((e, p, phi, act.bend(phi, np.full(phi.size, design.l0_m * (1 + e)), np.full(phi.size, p)).moment))
    scale = max(float(np.abs(m).max()) for *_, m in curves)
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("strain0", "pressure_Pa", "phi_rad", "moment_Nm", "loading")}
    for e, p, phi, m in curves:
        b = _loop(phi)
        for sgn, order, up in ((1.0, np.arange(phi.size), True), (-1.0, np.arange(phi.size)[::-1], False)):
            y = m + sgn * 0.5 * hysteresis * scale * b
            y = y * (1 + noise * rng.standard_normal(y.size)) + 0.1 * noise * scale * rng.standard_normal(y.size)
            rows["strain0"].append(np.full(phi.size, e))
            rows["pressure_Pa"].append(np.full(phi.size, p))
            rows["phi_rad"].append(phi[order])
            rows["moment_Nm"].append(y[order])
            rows["loading"].append(np.full(phi.size, up))
    return {k: np.concatenate(v) for k, v in rows.items()}


def write_csv(path, data: Mapping[str, np.ndarray], columns: list[str], comment: str = "") -> None:
    """Write columns (and a direction column from ``loading``) as a CSV readable by read_table."""
    lines = [f"# {c}" for c in comment.splitlines()] if comment else []
    has_dir = "loading" in data
    lines.append(",".join(columns + (["direction"] if has_dir else [])))
    n = len(data[columns[0]])
    for i in range(n):
        cells = [f"{float(data[c][i]):.9g}" for c in columns]
        if has_dir:
            cells.append("loading" if data["loading"][i] else "unloading")
        lines.append(",".join(cells))
    Path(path).write_text("\n".join(lines) + "\n")
