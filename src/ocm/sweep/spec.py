"""The sweep spec (a TOML file): the axes, what to compute per point, and the options of each.

Example (every key is documented in docs/sweep.md)::

    name = "around_table1"
    compute = ["actuator", "workspace"]   # the menu: ocm.sweep.menu.MENU
    design = "paper"                       # base design: a built-in name or a design TOML path
                                           # (default: the robot's first segment's design)
    robot = "paper"                        # base robot; with a design or design axes, its segments
                                           # get the point's design
    seed = 1                               # the random draws and the per-point seeds
    samples = 8                            # draws of the random axes (needed if one is random)

    [axes]
    L_m = [0.028, 0.030, 0.032]                      # a list
    theta_d_rad = {start = 0.36, stop = 0.42, num = 3}   # a range, both ends included
    N = {start = 8, stop = 12, step = 2}             # a range by step (integer keys)
    k_b_N_per_m = {uniform = [1000.0, 1600.0]}       # a random draw (also normal = [mean, sd],
                                                     # integers = [low, high], both ends included)

    [workspace]       # options of the workspace item
    step_Pa = 2000.0

    [lut]             # the LUT grid (ocm.lut.LUTGrid keys) of the LUT, workspace and payload items

The grid axes (lists and ranges) form a Cartesian product, in the order the spec lists
them (the last varies fastest); the random axes are drawn together ``samples`` times, so a
spec has ``product(grid sizes) x samples`` points (x 1 without random axes). The draws are
made once, here, from ``numpy.random.default_rng(seed)``, so a point's inputs never depend
on where or in what order it runs. An axis key is a design key, a robot segment key (set on
every segment), a robot key, or a setting of the experiment item's digital twin (its seed, its
model mismatch, its sensors' noise: :meth:`Sweep.twin_config`); its column in the results has
the key's name.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pydantic

from ocm.config import Frozen, build, read_toml
from ocm.design import Design, load_design, make_design
from ocm.errors import DesignError, retold
from ocm.lut.grid import LUTGrid
from ocm.robot.config import SegmentConfig, load_robot, make_robot
from ocm.twin.mismatch import MismatchParams

#: axis keys by where they go (the design's, each robot segment's, the robot's); ``name``,
#: ``design`` and the vector keys are not numbers and cannot be axes
DESIGN_KEYS = tuple(k for k in Design.model_fields if k != "name")
SEGMENT_KEYS = tuple(k for k in SegmentConfig.model_fields if k not in ("design", "backbone"))
ROBOT_KEYS = ("payload_kg", "tool_mass_kg", "pressure_min_Pa", "pressure_max_Pa")
#: the digital twin of the experiment item: its model mismatch (the fields of
#: :class:`ocm.twin.mismatch.MismatchParams`) and its sensors' noise (axis key -> (TwinConfig field,
#: field of its parameters)); the twin's seed is the ``seed`` axis (default: the spec's seed)
MISMATCH_KEYS = tuple(f.name for f in dataclasses.fields(MismatchParams))
NOISE_KEYS = {"hall_noise_V": ("hall", "noise_V"), "imu_noise_rad": ("imu", "noise_rad"),
              "imu_bias0_rad": ("imu", "bias0_rad"),
              "imu_bias_walk_rad_per_sqrt_s": ("imu", "bias_walk_rad_per_sqrt_s")}
TWIN_SETTINGS = (*MISMATCH_KEYS, *NOISE_KEYS)
TWIN_KEYS = ("seed", *TWIN_SETTINGS)
INTEGER_KEYS = ("N", "n", "floors", "seed")


def _key_list() -> str:
    return (f"design keys {', '.join(DESIGN_KEYS)}; robot segment keys {', '.join(SEGMENT_KEYS)}; "
            f"robot keys {', '.join(ROBOT_KEYS)}; the experiment twin's seed, mismatch keys "
            f"{', '.join(MISMATCH_KEYS)} and noise keys {', '.join(NOISE_KEYS)}")


class Values(Frozen):
    values: list[float]


class Range(Frozen):
    """``start`` to ``stop``, both included: ``num`` evenly spaced values, or steps of ``step``."""

    start: float
    stop: float
    num: int | None = pydantic.Field(default=None, description="number of values (>= 1)")
    step: float | None = pydantic.Field(default=None, gt=0, description="spacing, > 0")

    @pydantic.model_validator(mode="after")
    def _one_of(self) -> "Range":
        if (self.num is None) == (self.step is None):
            raise ValueError("give exactly one of num or step")
        if self.num is not None and self.num < 1:
            raise ValueError(f"num = {self.num}: an empty axis (num must be >= 1)")
        if self.step is not None and self.stop < self.start:
            raise ValueError(f"stop = {self.stop} is below start = {self.start}: an empty axis")
        return self

    def values(self) -> list[float]:
        if self.num is not None:
            return np.linspace(self.start, self.stop, self.num).tolist()
        count = int(math.floor((self.stop - self.start) / self.step * (1 + 1e-12))) + 1
        return [self.start + i * self.step for i in range(count)]


class Random(Frozen):
    """One random draw per sample: exactly one of ``uniform = [low, high]``, ``normal = [mean, sd]``,
    ``integers = [low, high]`` (both ends included)."""

    uniform: tuple[float, float] | None = None
    normal: tuple[float, float] | None = None
    integers: tuple[int, int] | None = None

    @pydantic.model_validator(mode="before")
    @classmethod
    def _pairs(cls, data: Any) -> Any:
        """TOML arrays for the (optional) pairs."""
        if isinstance(data, dict):
            return {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return data

    @pydantic.model_validator(mode="after")
    def _one_of(self) -> "Random":
        given = [k for k in ("uniform", "normal", "integers") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of uniform = [low, high], normal = [mean, sd], integers = [low, high]")
        lo, hi = getattr(self, given[0])
        if given[0] == "normal" and not hi > 0:
            raise ValueError(f"normal = [{lo}, {hi}]: the standard deviation must be > 0")
        if given[0] != "normal" and not hi > lo:
            raise ValueError(f"{given[0]} = [{lo}, {hi}]: high must exceed low")
        return self

    def draw(self, rng: np.random.Generator, n: int) -> list:
        if self.uniform is not None:
            return rng.uniform(*self.uniform, n).tolist()
        if self.normal is not None:
            return rng.normal(*self.normal, n).tolist()
        return rng.integers(self.integers[0], self.integers[1], n, endpoint=True).tolist()


class WorkspaceOptions(Frozen):
    """The workspace item: the pressure grid of ``ocm robot workspace`` (Pa) and the payload (kg)."""

    max_pressure_Pa: float = pydantic.Field(default=30e3, gt=0, description="highest pressure level (Pa)")
    step_Pa: float = pydantic.Field(default=2e3, gt=0, description="pressure step (Pa)")
    payload_kg: float = pydantic.Field(default=0.0, ge=0, description="payload at the tool point (kg)")


class PayloadOptions(Frozen):
    """The payload item: the bisection's upper bound and resolution (kg)."""

    max_kg: float = pydantic.Field(default=5.0, gt=0, description="largest payload tried (kg)")
    resolution_kg: float = pydantic.Field(default=1e-3, gt=0, description="bisection stops at this width (kg)")


class SquirmOptions(Frozen):
    """The squirm item: the strain of the straight stack, the bisection's range and resolution (Pa)."""

    strain: float = pydantic.Field(default=0.0, gt=-1, description="strain l/l0 - 1 of the straight stack")
    max_pressure_Pa: float = pydantic.Field(default=30e3, gt=0, description="highest pressure tried (Pa)")
    resolution_Pa: float = pydantic.Field(default=100.0, gt=0, description="bisection stops at this width (Pa)")


class ExperimentOptions(Frozen):
    """The experiment item: which experiment on the digital twin of the point's robot, and how long."""

    name: str = pydantic.Field(default="circle", description="rom, triangle, circle, points or load_ramp")
    quick: bool = pydantic.Field(default=True, description="the short form (one cycle, fewer points)")

    @pydantic.field_validator("name")
    @classmethod
    def _known(cls, v: str) -> str:
        from ocm.experiments import EXPERIMENTS

        if v not in EXPERIMENTS:
            raise ValueError(f"unknown experiment (allowed: {', '.join(EXPERIMENTS)})")
        return v


class Spec(Frozen):
    name: str = "sweep"
    compute: list[str] = pydantic.Field(min_length=1, description="menu items computed at every point")
    design: str | None = pydantic.Field(default=None, description="base design: built-in name or TOML path "
                                                                  "(default: the robot's first segment's)")
    robot: str = pydantic.Field(default="paper", description="base robot: built-in name or TOML path")
    seed: int = pydantic.Field(default=0, ge=0, description="seed of the random draws and per-point seeds")
    samples: int = pydantic.Field(default=0, ge=0, description="draws of the random axes")
    axes: dict[str, Any] = pydantic.Field(default_factory=dict)
    workspace: WorkspaceOptions = WorkspaceOptions()
    payload: PayloadOptions = PayloadOptions()
    squirm: SquirmOptions = SquirmOptions()
    experiment: ExperimentOptions = ExperimentOptions()
    lut: LUTGrid = LUTGrid()


class Point(Frozen):
    """One point of a sweep: its index in the spec's order and its axis values."""

    index: int
    values: dict[str, float | int]


class Sweep:
    """A validated spec, its axes and its points (:func:`load_spec`)."""

    def __init__(self, spec: Spec, source: str = "spec", base_dir: Path | None = None):
        from ocm.sweep.menu import MENU

        self.spec, self.source = spec, source
        unknown = [c for c in spec.compute if c not in MENU]
        if unknown:
            raise DesignError(f"{source}: compute = {unknown[0]!r}: not on the menu (allowed: {', '.join(MENU)})")
        twice = sorted({c for c in spec.compute if spec.compute.count(c) > 1})
        if twice:
            raise DesignError(f"{source}: compute lists {', '.join(twice)} more than once")
        self.base_dir = base_dir = (base_dir or Path(".")).resolve()
        self.robot = load_robot(_relative(spec.robot, base_dir))
        self.design = self.robot.designs[0] if spec.design is None else load_design(_relative(spec.design, base_dir))
        self.grid_axes: dict[str, list] = {}
        self.random_axes: dict[str, Random] = {}
        for key, raw in spec.axes.items():
            self._axis(key, raw)
        if self.random_axes and spec.samples < 1:
            raise DesignError(f"{source}: axes {', '.join(self.random_axes)} are random draws: set samples "
                              f"(the number of draws, >= 1)")
        if spec.samples and not self.random_axes:
            raise DesignError(f"{source}: samples = {spec.samples} but no axis is a random draw")
        settings = [k for k in self.axis_keys if k in TWIN_SETTINGS]
        if settings and "experiment" not in spec.compute:
            raise DesignError(f"{source}: axes {', '.join(settings)} are settings of the experiment item's digital "
                              f"twin: add \"experiment\" to compute, or drop them")
        self.points = self._expand()
        self._check_points()

    def _axis(self, key: str, raw: Any) -> None:
        where = f"{self.source}: axes.{key}"
        if key not in DESIGN_KEYS + SEGMENT_KEYS + ROBOT_KEYS + TWIN_KEYS:
            raise DesignError(f"{where}: unknown key; an axis is one of the {_key_list()}")
        if isinstance(raw, list):
            if not raw:
                raise DesignError(f"{where} = []: an empty axis (give at least one value)")
            values = raw
        elif isinstance(raw, dict) and any(k in raw for k in ("uniform", "normal", "integers")):
            axis = build(Random, raw, where)
            if key in INTEGER_KEYS and axis.integers is None:
                raise DesignError(f"{where}: {key} is an integer key: draw it with integers = [low, high]")
            self.random_axes[key] = axis
            return
        elif isinstance(raw, dict):
            values = build(Range, raw, where).values()
        else:
            raise DesignError(f"{where} = {raw!r}: expected a list, a range {{start, stop, num|step}} or a "
                              f"random draw {{uniform|normal|integers = [a, b]}}")
        out = []
        for v in values:
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise DesignError(f"{where}: value {v!r} is not a finite number")
            if key in INTEGER_KEYS:
                if float(v) != int(v):
                    raise DesignError(f"{where}: value {v!r}: {key} takes integers")
                v = int(v)
                if key == "seed" and v < 0:
                    raise DesignError(f"{where}: value {v}: a seed is >= 0")
            else:
                v = float(v)
            out.append(v)
        self.grid_axes[key] = out

    def _expand(self) -> list[Point]:
        grid = list(itertools.product(*self.grid_axes.values()))
        keys = list(self.grid_axes)
        if not self.random_axes:
            return [Point(index=i, values=dict(zip(keys, combo))) for i, combo in enumerate(grid)]
        rng = np.random.default_rng(self.spec.seed)
        draws = {k: a.draw(rng, self.spec.samples) for k, a in self.random_axes.items()}
        points = []
        for combo in grid:
            for s in range(self.spec.samples):
                values = dict(zip(keys, combo)) | {k: draws[k][s] for k in draws}
                points.append(Point(index=len(points), values=values))
        return points

    @property
    def axis_keys(self) -> list[str]:
        return list(self.grid_axes) + list(self.random_axes)

    def design_of(self, point: Point) -> Design:
        """The point's design (DesignError naming the bad value)."""
        changes = {k: v for k, v in point.values.items() if k in DESIGN_KEYS}
        return make_design(self.design.model_dump() | changes) if changes else self.design

    def replaces_design(self, point: Point) -> bool:
        """Does the point put its own design on the robot's segments (a spec design or a design axis)?"""
        return self.spec.design is not None or any(k in DESIGN_KEYS for k in point.values)

    def robot_data(self, point: Point) -> dict:
        """The point's robot keys (without the segments' designs: :func:`ocm.sweep.menu.point_robot`)."""
        data = self.robot.model_dump()
        for k, v in point.values.items():
            if k in ROBOT_KEYS:
                data[k] = v
            elif k in SEGMENT_KEYS:
                for seg in data["segments"]:
                    seg[k] = v
        return data

    def twin_config(self, point: Point):
        """The :class:`ocm.twin.plant.TwinConfig` of the point's experiment: the default twin with the
        point's mismatch and noise keys (DesignError naming the bad value)."""
        from ocm.twin.plant import TwinConfig

        cfg = TwinConfig()
        mismatch = {k: float(v) for k, v in point.values.items() if k in MISMATCH_KEYS}
        changes = {"mismatch": dataclasses.replace(cfg.mismatch, **mismatch)} if mismatch else {}
        for k, v in point.values.items():
            if k in NOISE_KEYS:
                part, name = NOISE_KEYS[k]
                keys = {f: key for key, (pt, f) in NOISE_KEYS.items() if pt == part}
                with retold(keys, DesignError):  # one key at a time: the error names the axis key the spec wrote
                    changes[part] = dataclasses.replace(changes.get(part, getattr(cfg, part)), **{name: float(v)})
        return cfg.with_(**changes)

    def _check_points(self) -> None:
        """Every point's design, robot and twin are valid; else one error naming each bad point (up to 10)."""
        bad = []
        for p in self.points:
            try:
                self.design_of(p)
                if any(k in SEGMENT_KEYS + ROBOT_KEYS for k in p.values):
                    make_robot(self.robot_data(p))
                if any(k in TWIN_SETTINGS for k in p.values):
                    try:
                        self.twin_config(p)
                    except DesignError as exc:
                        raise DesignError(f"twin: {exc}") from None
            except DesignError as exc:
                bad.append(f"point {p.index} ({describe(p)}): {exc}".replace("\n", "; "))
        if bad:
            more = f"\n... and {len(bad) - 10} more" if len(bad) > 10 else ""
            raise DesignError(f"{self.source}: {len(bad)} of {len(self.points)} points are outside the valid range:\n"
                              + "\n".join(bad[:10]) + more)

    @property
    def digest(self) -> str:
        """SHA-256 of the validated spec and the resolved base design and robot (what a resume checks)."""
        blob = json.dumps({"spec": self.spec.model_dump(mode="json"), "design": self.design.digest,
                           "robot": self.robot.model_dump(mode="json")}, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()


def describe(point: Point) -> str:
    return ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}" for k, v in point.values.items())


def _relative(source: str, base_dir: Path) -> str:
    """A TOML path in a spec is relative to the spec's folder (a built-in name stays as it is)."""
    return str(base_dir / source) if source.endswith(".toml") and not Path(source).is_absolute() else source


def load_spec(path: str | Path) -> Sweep:
    """Read and validate a sweep spec TOML (DesignError naming the spec's key and what is allowed)."""
    path = Path(path)
    return Sweep(build(Spec, read_toml(path), f"spec {path}"), f"spec {path}", path.parent)


def sweep_from_dict(data: dict, source: str = "spec", base_dir: str | Path | None = None) -> Sweep:
    """A :class:`Sweep` from a mapping of spec keys (the TOML file's content); relative TOML paths
    in it are relative to ``base_dir`` (default: the working directory)."""
    return Sweep(build(Spec, data, source), source, None if base_dir is None else Path(base_dir))
