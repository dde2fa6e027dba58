"""References for the controllers: sampled targets with their configurations and the open-loop
pressures of the inverse model (eqs. 26, 36), checked for reachability before anything runs.

A :class:`Reference` holds, at every control tick ``t_k``: the target configuration
``su`` (S, ux, uy), the tool position and the tip orientation it means, the tool force along
gravity the feed-forward assumes, and the feed-forward of the inverse model evaluated a
``lead_s`` ahead (``su_ff``, ``pressures``): the controller knows the nominal lag of regulators
and mechanics and starts early, as a model-based trajectory controller does.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ocm.errors import DesignError, RangeError
from ocm.robot.segment import su_to_quaternion, tool_position


@dataclass(frozen=True)
class Reference:
    """Sampled reference (arrays over ticks, SI): ``t`` (N,), ``su`` (N, 3), ``position`` (N, 3)
    world, ``quat_base`` (N, 4), ``tool_force_N`` (N,) along gravity assumed by the
    feed-forward, ``su_ff`` (N, 3) and ``pressures`` (N, 3) Pa of the inverse model ``lead_s``
    ahead, ``payload_kg`` the payload both assume."""

    t: np.ndarray
    su: np.ndarray
    position: np.ndarray
    quat_base: np.ndarray
    tool_force_N: np.ndarray
    su_ff: np.ndarray
    pressures: np.ndarray
    payload_kg: float
    lead_s: float

    @cached_property
    def rows(self) -> dict:
        """The arrays as nested Python lists, for the control loop (float arithmetic is faster
        than on numpy scalars)."""
        return {k: getattr(self, k).tolist() for k in ("su", "su_ff", "pressures", "tool_force_N")}

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0]) if self.t.size > 1 else 0.0

    def __len__(self) -> int:
        return int(self.t.size)


def _lead(x, t, lead_s):
    """Samples of ``x`` (N, ...) at ``t + lead_s``, holding the last value (linear interpolation)."""
    tl = np.minimum(t + lead_s, t[-1])
    return np.stack([np.interp(tl, t, x[:, c]) for c in range(x.shape[1])], axis=-1)


def _first_bad(ok, t, what, values, reason):
    k = int(np.flatnonzero(~ok)[0])
    why = f": {reason[k]}" if reason is not None and reason[k] else ""
    raise RangeError(f"{what} is not reachable at t = {t[k]:.3f} s ({int((~ok).sum())} of {ok.size} samples): "
                     f"{np.round(values[k] * 1e3, 2).tolist()} mm{why}")


def configuration_reference(model, t, su, payload_kg=0.0, tool_force_N=None, lead_s=0.0, limits=None,
                            what="reference") -> Reference:
    """Reference from sampled configurations ``su`` (N, 3) at times ``t`` (N,) (s).

    RangeError, before anything runs, if a sample needs pressures outside the model's range
    or the plant's ``limits`` (:class:`ocm.plant.PressureLimits`), or strains outside the limits.
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    su = np.asarray(su, dtype=float).reshape(-1, 3)
    if t.size != su.shape[0] or t.size < 2 or np.any(np.diff(t) <= 0) or not np.all(np.isfinite(su)):
        raise DesignError(f"{what}: need >= 2 strictly increasing times and as many finite configurations")
    if lead_s < 0:
        raise DesignError(f"{what}: lead_s = {lead_s!r} must be >= 0")
    w = np.zeros(t.size) if tool_force_N is None else np.broadcast_to(np.asarray(tool_force_N, float), t.shape).copy()
    lengths = su @ model.segment.lengths_matrix().T  # eq. 26
    if np.any(lengths <= 0):
        _first_bad(np.all(lengths > 0, axis=1), t, what + " (column lengths must be > 0)", lengths, None)
    su_ff = _lead(su, t, lead_s)
    w_ff = np.interp(np.minimum(t + lead_s, t[-1]), t, w)
    f = w_ff[:, None] * model.down
    P, ok, reason = model.pressures_for(np.concatenate([su_ff, su]), payload_kg,
                                        np.concatenate([f, w[:, None] * model.down]))
    ok = ok[: t.size] & ok[t.size:]
    P = P[: t.size]
    if limits is not None:
        inside = np.all((P >= limits.min_Pa) & (P <= limits.max_Pa), axis=1)
        reason = np.where(ok | inside, reason[: t.size],
                          f"needs pressures outside the plant's limits {limits.min_Pa:g}..{limits.max_Pa:g} Pa")
        ok &= inside
    else:
        reason = reason[: t.size]
    if not np.all(ok):
        _first_bad(ok, t, what + " (tool position)", model_positions(model, su), reason)
    return Reference(t=t, su=su, position=model_positions(model, su), quat_base=quaternions(su), tool_force_N=w,
                     su_ff=su_ff, pressures=P, payload_kg=float(payload_kg), lead_s=float(lead_s))


def positions_to_su(model, t, position, what="trajectory") -> np.ndarray:
    """Configurations (N, 3) of tool positions (N, 3), world (m), sampled at ``t`` (N,) (s);
    RangeError naming the first sample that no constant-curvature arc reaches."""
    position = np.asarray(position, dtype=float).reshape(-1, 3)
    su, ok = model.su_for_position(position)
    ok = np.asarray(ok) & np.all(np.isfinite(su), axis=-1)
    if not np.all(ok):
        _first_bad(ok, np.asarray(t, float), what, position, np.full(ok.shape, "no constant-curvature arc reaches it"))
    return su


def position_reference(model, t, position, payload_kg=0.0, tool_force_N=None, lead_s=0.0, limits=None,
                       what="trajectory") -> Reference:
    """Reference from sampled tool positions (N, 3), world (m); RangeError if any is unreachable."""
    su = positions_to_su(model, t, position, what)
    return configuration_reference(model, t, su, payload_kg, tool_force_N, lead_s, limits, what)


def model_positions(model, su) -> np.ndarray:
    """Tool positions (N, 3), world (m), of configurations ``su`` (N, 3)."""
    g = model.geometry
    return np.array([tool_position(tuple(s), g) for s in np.asarray(su, dtype=float)])


def quaternions(su) -> np.ndarray:
    """Tip orientations (N, 4) in the base frame of configurations ``su`` (N, 3)."""
    return np.array([su_to_quaternion(tuple(s)) for s in np.asarray(su, dtype=float)])

