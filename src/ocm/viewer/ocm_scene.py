"""The OCM drawn twice: the full N-layer truss (:mod:`ocm.stack`) beside the per-layer model
(:mod:`ocm.actuator`), at a strain, a pressure and a bending angle.

Full model: ``Stack.solve(l, P)`` (straight) or ``Stack.bend([phi], l, P)`` (the top plate turned by
phi about an in-plane axis at backbone length l); its layers are not all the same height (the end
layers are held by the plates), so each facet is coloured by its layer's strain ``h_j / (l0 / N) - 1``.
Read-outs: the axial force F_A (N, push positive), the moment (N m), the fold margin (rad, the smallest
distance of a hinge angle from its fold limit: how close the pattern is to folding flat).
Per-layer model: every layer the same (``actuator.surface``), F_A(eps, P) (eq. 23) and its moment.
Both with the base at z = 0 and the axis along +z; the per-layer model is drawn shifted along +x.
"""

from __future__ import annotations

import numpy as np

from ocm.actuator import Actuator, surface
from ocm.errors import RangeError
from ocm.stack import Stack
from ocm.viewer.scene import rounded

#: the state a page opens at: strain, gauge pressure (Pa), bending angle (rad)
FIRST_STATE = (-0.2, 20e3, 0.0)


class OCMScene:
    """Both models of one design, solved on request (one Stack and one Actuator, reused)."""

    def __init__(self, design):
        self.design = design
        self.stack = Stack(design)
        self.actuator = Actuator(design)

    def info(self) -> dict:
        d = self.design
        return {"name": d.name, "l0_m": d.l0_m, "N": d.N, "n": d.n, "radius_m": d.ring_radius,
                "strain_min": d.strain_min, "strain_max": d.strain_max}

    def page(self, mode: str = "ocm_pose") -> dict:
        """The page data (:func:`ocm.viewer.page.html`) of both models at :data:`FIRST_STATE`: ``mode``
        "ocm_pose" (exported: that state) or "ocm" (served: sliders for the state)."""
        return {"mode": mode, "robot": None, "ocm": self.info(), "ocm_state": self.state(*FIRST_STATE),
                "title": f"ocm view: OCM {self.design.name}"}

    def state(self, strain: float, pressure_Pa: float, bend_rad: float = 0.0) -> dict:
        """Both models at ``strain`` (eps = l / l0 - 1), gauge ``pressure_Pa`` and bending ``bend_rad``."""
        d = self.design
        if not (d.strain_min <= strain <= d.strain_max):
            raise RangeError(f"strain {strain:g} is outside the design's operating range "
                             f"[{d.strain_min:g}, {d.strain_max:g}]")
        length = d.l0_m * (1.0 + strain)
        phi_max = float(self.stack.phi_max(length))
        if not (0.0 <= bend_rad <= phi_max):
            raise RangeError(f"bending angle {np.degrees(bend_rad):.3g} deg is outside [0, {np.degrees(phi_max):.3g}] "
                             f"deg at strain {strain:g}")
        st = self.stack.bend([bend_rad], length, pressure_Pa)[-1] if bend_rad > 0 else \
            self.stack.solve(length, pressure_Pa)
        mesh = self.stack.mesh
        per_layer = len(mesh.facets) // d.N
        layer_strain = st.heights / (d.l0_m / d.N) - 1.0
        pts, facets = surface(self.actuator, bend_rad, length, pressure_Pa)
        per = self.actuator.bend(bend_rad, length, pressure_Pa) if bend_rad > 0 else None
        return {
            "strain": strain, "pressure_Pa": pressure_Pa, "bend_rad": bend_rad, "phi_max_rad": phi_max,
            "full": {"points": rounded(st.X), "facets": mesh.facets.tolist(),
                     "facet_strain": np.repeat(layer_strain, per_layer).round(6).tolist(),
                     "layer_strain": layer_strain.round(6).tolist(), "force_N": float(st.force),
                     "moment_Nm": float(st.moment), "fold_margin_rad": float(st.fold_margin)},
            "layer": {"points": rounded(pts), "facets": np.asarray(facets).tolist(),
                      "force_N": float(np.asarray(self.actuator.force(strain, pressure_Pa))),
                      "moment_Nm": float(per.moment) if per is not None else 0.0},
        }
