"""Cross-check of the side-held finger against the full N-layer model (:mod:`ocm.stack`).

The full model is bent with its top plate on the same held-side path: at bending angle phi the
plate centre sits at the end of a constant-curvature backbone of length s(phi)
(:meth:`Finger.s_of`), so the plate's inner corner keeps the held side's length l0; the
intermediate rings, shared-ring creases and all inner nodes are free (``Stack.bend``). Its
generalised force ``G = dPi/dphi`` along the path is the central difference of the full model's
energy at phi +- :data:`STEP`; the free finger's angle is where G = 0 (secant from the per-layer
angle). docs/model.md section 13, "Gripper: cross-check".
"""

from __future__ import annotations

from ocm.errors import ConvergenceError
from ocm.gripper.finger import Finger
from ocm.stack import Stack

STEP = 2e-3  # rad, central-difference step of the full model's path energy


def stack_generalised_force(finger: Finger, stack: Stack, phi: float, P: float) -> float:
    """G = dPi/dphi (N m) of the full model along the held-side path at phi (rad), P (Pa)."""
    e = [stack.bend([p], float(finger.s_of(p)), P)[-1].energy for p in (phi - STEP, phi + STEP)]
    return (e[1] - e[0]) / (2 * STEP)


def stack_free_angle(finger: Finger, P: float, stack: Stack | None = None, tol: float = 1e-3,
                     max_iter: int = 8) -> dict:
    """Free finger angle (rad) at P (Pa) by the full model, by secant steps from the per-layer
    angle; returns both angles, the fingertips and the full model's G at the per-layer angle."""
    stack = stack or Stack(finger.design)
    phi_l = finger.free_angle(P)
    a, b = phi_l, min(phi_l + 0.05, finger.phi_limit - STEP)
    ga, gb = stack_generalised_force(finger, stack, a, P), stack_generalised_force(finger, stack, b, P)
    g_at_layer = ga
    for _ in range(max_iter):
        c = b - gb * (b - a) / (gb - ga)
        c = min(max(c, STEP), finger.phi_limit - STEP)
        if abs(c - b) < tol:
            b = c
            break
        a, ga, b, gb = b, gb, c, stack_generalised_force(finger, stack, c, P)
    else:
        raise ConvergenceError(f"full-model finger angle at {P:g} Pa: no convergence in {max_iter} secant steps")
    tip_l, tip_s = finger.pose(phi_l), finger.pose(b)
    return {"pressure_Pa": float(P), "phi_layer_rad": phi_l, "phi_stack_rad": float(b),
            "G_stack_at_layer_Nm": float(g_at_layer),
            "tip_distance_m": float(((tip_l.tip_radial - tip_s.tip_radial) ** 2 + (tip_l.tip_z - tip_s.tip_z) ** 2)
                                    ** 0.5)}
