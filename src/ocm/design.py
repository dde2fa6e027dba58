"""The OCM actuator design (paper Table 1) and the pattern geometry that follows from it.

A Yoshimura layer is cut from rows of isosceles triangles of base ``L`` and base angle
``theta_d``, rolled into an ``n``-sided cylinder; ``N`` layers make one OCM of
manufactured length ``l0``. Keys carry SI units in their names.
"""

from __future__ import annotations

import hashlib
import json
import math
from functools import cached_property
from pathlib import Path

import pydantic

from ocm.config import Frozen, build, builtin_or_path, read_toml


class Design(Frozen):
    """One OCM design. All values SI.

    ``k_b_N_per_m`` is the bar spring constant of eqs. 5/16 and ``k_h_N`` the hinge
    stiffness per unit hinge length and radian squared of eqs. 6/17 (N m / m / rad^2 = N);
    see docs/model.md for why Table 1's printed "1.3 N/m" is read as 1.3 N/mm.
    ``strain_min``/``strain_max`` are the configured operating limits (the prototype's
    +-60 %), inside the geometric range (-1, eps*].
    ``pressure_area_scale`` multiplies the pressure work of eq. 3, ``Pi = U - a P (V - V0)``: the
    film's effective pressure area relative to the model's polyhedron (1 = the model as printed;
    a fitted constant, see docs/model.md section 7, "Calibrated design").
    """

    name: str = "custom"
    L_m: float = pydantic.Field(gt=0, le=1.0, description="triangle base L (m)")
    theta_d_rad: float = pydantic.Field(gt=0, lt=math.pi / 2, description="triangle base angle (rad), in (0, pi/2)")
    N: int = pydantic.Field(ge=1, le=1000, description="number of layers")
    l0_m: float = pydantic.Field(gt=0, description="manufactured (rest) length l0 (m)")
    n: int = pydantic.Field(default=4, ge=3, le=64, description="polygon sides of the cross-section, >= 3")
    k_b_N_per_m: float = pydantic.Field(gt=0, description="bar stiffness k_b (N/m)")
    k_h_N: float = pydantic.Field(ge=0, description="hinge stiffness k_h (N m/m/rad^2)")
    mass_kg: float = pydantic.Field(default=0.013, ge=0, description="mass of one OCM (kg)")
    strain_min: float = pydantic.Field(default=-0.6, gt=-1, lt=0, description="operating strain limit, lower")
    strain_max: float = pydantic.Field(default=0.6, gt=0, description="operating strain limit, upper")
    pressure_area_scale: float = pydantic.Field(default=1.0, gt=0, le=100.0,
                                                description="scale a of the pressure work a P (V - V0), eq. 3")

    @pydantic.model_validator(mode="after")
    def _geometry(self) -> "Design":
        h0, h_max = self.l0_m / self.N, self.L_m * math.tan(self.theta_d_rad)
        if h0 >= h_max:
            raise ValueError(
                f"l0_m/N = {h0:.6g} m must be below the fully deployed layer height "
                f"h_max = L tan(theta_d) = {h_max:.6g} m"
            )
        eps_star = self.N * h_max / self.l0_m - 1.0
        if self.strain_max > eps_star:
            raise ValueError(f"strain_max = {self.strain_max} must not exceed eps* = {eps_star:.6g}")
        return self

    # --- pattern geometry (flat crease pattern), all SI ---------------------------
    @property
    def h0(self) -> float:
        """Rest layer height l0/N (m)."""
        return self.l0_m / self.N

    @property
    def h_max(self) -> float:
        """Fully deployed layer height L tan(theta_d) (m), the paper's eps* bound."""
        return self.L_m * math.tan(self.theta_d_rad)

    @property
    def eps_star(self) -> float:
        """Largest geometric strain N h_max / l0 - 1."""
        return self.N * self.h_max / self.l0_m - 1.0

    @property
    def ring_radius(self) -> float:
        """Circumradius R = L / (2 sin(pi/n)) of the end rings (m)."""
        return self.L_m / (2.0 * math.sin(math.pi / self.n))

    @property
    def side(self) -> float:
        """Triangle side a = L / (2 cos theta_d) (m): the diagonals' pattern length."""
        return self.L_m / (2.0 * math.cos(self.theta_d_rad))

    @property
    def tri_height(self) -> float:
        """Triangle height h_t = (L/2) tan theta_d (m): half the deployed layer height."""
        return 0.5 * self.L_m * math.tan(self.theta_d_rad)

    @property
    def flat_foldable(self) -> bool:
        """True when the layer folds flat stress-free: theta_d = pi/(2n)."""
        return math.isclose(self.theta_d_rad, math.pi / (2 * self.n), rel_tol=1e-9)

    @cached_property
    def digest(self) -> str:
        """SHA-256 of the canonical JSON of every parameter (for LUT metadata); a pressure area
        scale of 1 is left out, so designs (and their cached LUTs) from before it existed keep theirs."""
        data = self.model_dump()
        if data["pressure_area_scale"] == 1.0:
            del data["pressure_area_scale"]
        blob = json.dumps(data, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()

    def replace(self, **changes) -> "Design":
        """A validated copy with some parameters changed."""
        return make_design({**self.model_dump(), **changes})


def make_design(data: dict) -> Design:
    """Validate a mapping of design keys into a :class:`Design` (DesignError if bad)."""
    return build(Design, data, "design")


#: Table 1 of the paper, with k_b read as 1.3 N/mm (docs/model.md, "Stiffness units").
PAPER = make_design(
    dict(
        name="paper",
        L_m=0.030,
        theta_d_rad=math.pi / 8,
        N=10,
        l0_m=0.040,
        n=4,
        k_b_N_per_m=1300.0,
        k_h_N=0.1,
        mass_kg=0.013,
    )
)

#: Data file of the calibrated built-ins: written by ``ocm fit robot paper --out ... --design-ref paper_fit``.
PAPER_FIT_FILE = Path(__file__).parent / "data" / "paper_fit.toml"

#: Table 1 with the stiffness fitted to the paper's robot-level figures (Tables 2-3, Fig. 7A);
#: docs/model.md section 7, "Calibrated design".
PAPER_FIT = make_design(read_toml(PAPER_FIT_FILE, "design"))

BUILTIN = {"paper": PAPER, "paper_fit": PAPER_FIT}


def load_design(source: str | Path | None = None) -> Design:
    """A built-in design by name (default ``paper``) or a TOML file with a ``[design]`` table."""
    if source is None:
        return PAPER
    found = builtin_or_path(source, BUILTIN, "design")
    return found if isinstance(found, Design) else make_design(read_toml(found, "design"))


def design_to_toml(design: Design) -> str:
    """The TOML text of a design (a ``[design]`` table), loadable by :func:`load_design`."""
    import tomli_w

    return tomli_w.dumps({"design": design.model_dump()})
