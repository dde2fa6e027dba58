"""The grid schema of a lookup table (:class:`LUTGrid`, a validated configuration; docs/model.md
section 6): what :func:`ocm.lut.build.build_lut` tabulates and the cache's file names hash."""

from __future__ import annotations

import pydantic

from ocm.config import Frozen
from ocm.design import Design
from ocm.errors import DesignError

#: Largest default strain for the ``prescribed`` inner mode: its kinematic path is
#: singular at eps* (dr/dh ~ 1/sqrt(h_max - h)); see docs/model.md section 6.
PRESCRIBED_STRAIN_MAX = 1.8


class LUTGrid(Frozen):
    """Grid of a lookup table (SI). ``None`` picks the documented default.

    Axial tables: uniform in strain (``n_strain`` nodes over [strain_min, strain_max])
    and pressure (step ``pressure_step_Pa``); the inverted tables have ``n_force``
    nodes along the normalised force. Bending tables: uniform in initial strain
    eps0 = s/l0 - 1, in the wedge fraction w = phi R / s (``n_bend_angle`` nodes over
    [0, bend_angle_fraction_max]) and in pressure (step ``bend_pressure_step_Pa``).
    """

    strain_min: float | None = pydantic.Field(default=None, gt=-1.0, description="lowest strain (default -0.99)")
    strain_max: float | None = pydantic.Field(
        default=None, description="highest strain (default eps* relaxed, 1.8 prescribed)"
    )
    n_strain: int = pydantic.Field(default=129, ge=4, le=20001, description="strain nodes of the forward table")
    pressure_min_Pa: float = pydantic.Field(default=0.0, ge=-101_325.0, description="lowest gauge pressure (Pa)")
    pressure_max_Pa: float = pydantic.Field(default=40_000.0, description="highest gauge pressure (Pa)")
    pressure_step_Pa: float = pydantic.Field(default=2_000.0, gt=0, description="pressure step (Pa)")
    n_force: int = pydantic.Field(default=129, ge=4, le=20001, description="nodes along the normalised force")
    force_min_N: float | None = pydantic.Field(default=None,
                                               description="optional: refuse strain queries below this force")
    force_max_N: float | None = pydantic.Field(default=None,
                                               description="optional: refuse strain queries above this force")
    bending: bool = pydantic.Field(default=True, description="also build the bending tables")
    bend_strain_min: float | None = pydantic.Field(default=None, gt=-1.0, description="default: strain_min")
    bend_strain_max: float | None = pydantic.Field(default=None, description="default: strain_max")
    n_bend_strain: int = pydantic.Field(default=49, ge=4, le=2001)
    n_bend_angle: int = pydantic.Field(default=33, ge=4, le=2001)
    bend_angle_fraction_max: float = pydantic.Field(
        default=0.98, gt=0, lt=1, description="largest phi as a fraction of phi_max = s/R"
    )
    bend_pressure_step_Pa: float = pydantic.Field(default=2_500.0, gt=0)
    n_bend_moment: int = pydantic.Field(default=33, ge=4, le=2001, description="nodes along the normalised moment")

    @pydantic.model_validator(mode="after")
    def _order(self) -> "LUTGrid":
        if self.pressure_max_Pa <= self.pressure_min_Pa:
            raise ValueError(f"pressure_max_Pa = {self.pressure_max_Pa} must exceed "
                             f"pressure_min_Pa = {self.pressure_min_Pa}")
        for lo, hi, what in (
            (self.strain_min, self.strain_max, "strain"),
            (self.bend_strain_min, self.bend_strain_max, "bend_strain"),
            (self.force_min_N, self.force_max_N, "force"),
        ):
            if lo is not None and hi is not None and hi <= lo:
                raise ValueError(f"{what}_max = {hi} must exceed {what}_min = {lo}")
        return self

    def resolve(self, design: Design, inner: str) -> dict:
        """The concrete ranges for a design (defaults filled in), checked against eps*."""
        e_lo = -0.99 if self.strain_min is None else self.strain_min
        if self.strain_max is not None:
            e_hi = self.strain_max
        else:
            e_hi = design.eps_star if inner == "relaxed" else min(PRESCRIBED_STRAIN_MAX, design.eps_star)
        b_lo = e_lo if self.bend_strain_min is None else self.bend_strain_min
        b_hi = e_hi if self.bend_strain_max is None else self.bend_strain_max
        for name, v in (("strain_max", e_hi), ("bend_strain_max", b_hi)):
            if v > design.eps_star:
                raise DesignError(f"LUT grid: {name} = {v} exceeds eps* = {design.eps_star:.6g} "
                                  f"of design {design.name!r}")
        for name, lo, hi in (("strain", e_lo, e_hi), ("bend_strain", b_lo, b_hi)):
            if hi <= lo:
                raise DesignError(f"LUT grid: {name}_max = {hi:.6g} must exceed {name}_min = {lo:.6g}")
        return dict(strain=(e_lo, e_hi), bend_strain=(b_lo, b_hi))
