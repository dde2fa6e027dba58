"""`ocm stack solve|bend|show`: the full N-layer bar-and-hinge model at the command line.
SI units throughout (m, Pa, N, rad)."""

from __future__ import annotations

import csv
import json
import time

import click
import numpy as np
from tqdm import tqdm

from ocm.cli.out import made_dir, made_file, out_dir, out_file
from ocm.cli.values import floats
from ocm.design import load_design
from ocm.errors import RangeError
from ocm.stack import Stack
from ocm.stack.plot import show_state


def _range(text: str, what: str, example: str) -> np.ndarray:
    """START:STOP:COUNT -> COUNT evenly spaced values (both ends included); ``example``: one for the flag."""
    parts = text.split(":")
    try:
        start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
    except (IndexError, ValueError):
        raise RangeError(f"{what} {text!r}: expected START:STOP:COUNT, e.g. {example}") from None
    if len(parts) != 3 or count < 1:
        raise RangeError(f"{what} {text!r}: expected START:STOP:COUNT with COUNT >= 1")
    return np.linspace(start, stop, count)


def _model_options(f):
    f = click.option("--design", "design_src", default=None, metavar="FILE|NAME",
                     help="Design TOML file with a [design] table, or a built-in name (default: paper).")(f)
    f = click.option("--ring-creases/--no-ring-creases", default=True, show_default=True,
                     help="Creases along the shared rings fold with stiffness k_h.")(f)
    f = click.option("--ends", type=click.Choice(["plates", "free"]), default="plates", show_default=True,
                     help="End rings bonded to rigid plates, or free to breathe in the plates' planes.")(f)
    f = click.option("--rings", type=click.Choice(["free", "rigid"]), default="free", show_default=True,
                     help="Shared rings free in 3-D, or held to their n-gon (the per-layer model's freedom).")(f)
    return f


def _stack(design_src, ring_creases, ends, rings) -> Stack:
    return Stack(load_design(design_src), ring_creases=ring_creases, ends=ends, rings=rings)


def _summary(st: Stack, states, t0: float, extra: dict) -> dict:
    return {
        "design": st.design.name,
        "design_sha256": st.design.digest,
        "ring_creases": st.mesh.ring_creases,
        "ends": st.ends,
        "rings": st.rings,
        **st.counts(),
        "states": len(states),
        "newton_iterations": int(sum(s.iterations for s in states)),
        "worst_residual_N": float(max(s.residual for s in states)),
        "smallest_fold_margin_rad": float(min(s.fold_margin for s in states)),
        "wall_time_s": time.perf_counter() - t0,
        **extra,
    }


@click.group("stack")
def command() -> None:
    """The full N-layer bar-and-hinge model with pressure (high-fidelity actuator model)."""


@command.command("solve")
@_model_options
@click.option("--pressures", default="0,10000,20000,30000", show_default=True, metavar="LIST_Pa",
              help="Gauge pressures (Pa), comma-separated.")
@click.option("--lengths", default=None, metavar="START:STOP:COUNT",
              help="Prescribed lengths (m), solved in this order. Default: the operating range "
                   "l0 (1 + strain_min) .. l0 (1 + strain_max) in steps of at most 1 mm.")
@out_dir("force.csv, layers.csv, summary.json", required=True, help="Folder for force.csv, layers.csv, "
         "summary.json.")
def solve_cmd(design_src, ring_creases, ends, rings, pressures, lengths, out):
    """Force-length curves by displacement control: force.csv, layers.csv, summary.json.

    Example: ocm stack solve --pressures 0,30000 --lengths 0.04:0.02:41 --out out/stack
    """
    st = _stack(design_src, ring_creases, ends, rings)
    d = st.design
    P = floats(pressures, "--pressures")
    if lengths is None:
        lo, hi = d.l0_m * (1 + d.strain_min), d.l0_m * (1 + d.strain_max)
        L = np.linspace(lo, hi, int(np.ceil((hi - lo) / 1e-3 - 1e-9)) + 1)
    else:
        L = _range(lengths, "--lengths", "0.04:0.02:21 (m)")
    st.check_length(L)
    for p in P:
        st.check_pressure(p)
    made_dir(out)
    t0 = time.perf_counter()
    results = []
    with tqdm(total=len(P) * len(L), desc="stack solve", unit="state") as bar:
        for p in P:
            results.append((p, st.path(L, p, progress=lambda s: bar.update())))
    with (out / "force.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["pressure_Pa", "length_m", "force_N"])
        for p, states in results:
            w.writerows([p, s.length, s.force] for s in states)
    with (out / "layers.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["pressure_Pa", "length_m", "layer", "height_m"])
        for p, states in results:
            for s in states:
                w.writerows([p, s.length, j + 1, h] for j, h in enumerate(s.heights))
    everything = [s for _, states in results for s in states]
    unstable = [{"pressure_Pa": p, "length_m": s.length} for p, states in results for s in states
                if st.stability(s) < 0]
    summary = _summary(st, everything, t0, {"unstable_states": unstable})
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    click.echo(f"{len(everything)} states, {summary['newton_iterations']} Newton iterations, worst residual "
               f"{summary['worst_residual_N']:.3g} N, {len(unstable)} unstable -> {out}")


@command.command("bend")
@_model_options
@click.option("--length", type=float, default=None, help="Length l (m), each layer's chord l/N. Default: l0.")
@click.option("--pressures", default="0", show_default=True, metavar="LIST_Pa", help="Gauge pressures (Pa).")
@click.option("--phis", default=None, metavar="START:STOP:COUNT",
              help="Bending angles (rad), increasing. Default: 0 .. half the fold limit, 11 values.")
@out_dir("bending.csv, summary.json", required=True, help="Folder for bending.csv, summary.json.")
def bend_cmd(design_src, ring_creases, ends, rings, length, pressures, phis, out):
    """Prescribed top-plate rotations: bending.csv (moment = plate reaction moment) and summary.json.

    Example: ocm stack bend --length 0.04 --pressures 0,10000 --phis 0:0.8:9 --out out/bend
    """
    st = _stack(design_src, ring_creases, ends, rings)
    length = st.design.l0_m if length is None else length
    st.check_length(length)
    P = floats(pressures, "--pressures")
    angles = np.linspace(0.0, 0.5 * st.phi_max(length), 11) if phis is None else _range(phis, "--phis", "0:0.8:9 (rad)")
    made_dir(out)
    t0 = time.perf_counter()
    results = []
    with tqdm(total=len(P) * len(angles), desc="stack bend", unit="state") as bar:
        for p in P:
            results.append((p, st.bend(angles, length, p, progress=lambda s: bar.update())))
    with (out / "bending.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["pressure_Pa", "length_m", "phi_rad", "moment_Nm", "s_m"])
        for p, states in results:
            w.writerows([p, length, s.phi, s.moment, s.s] for s in states)
    everything = [s for _, states in results for s in states]
    s_dev = max(abs(s.s - length) for s in everything)
    summary = _summary(st, everything, t0, {"max_backbone_deviation_m": s_dev})
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    click.echo(f"{len(everything)} states, max |s - l| = {s_dev * 1e3:.4f} mm -> {out}")


@command.command("show")
@_model_options
@click.option("--length", type=float, required=True, help="Length l (m).")
@click.option("--pressure", type=float, default=0.0, show_default=True, help="Gauge pressure (Pa).")
@click.option("--bend", "phi", type=float, default=0.0, show_default=True, help="Bending angle (rad).")
@out_file("stack.png", required=True, help="PNG file to write.")
def show_cmd(design_src, ring_creases, ends, rings, length, pressure, phi, out):
    """A 3-D picture of the deformed stack, bars coloured by strain (PNG).

    Example: ocm stack show --length 0.025 --pressure 20000 --out stack.png
    """
    st = _stack(design_src, ring_creases, ends, rings)
    state = st.bend([phi], length, pressure)[-1] if phi else st.solve(length, pressure)
    show_state(state, st.mesh, made_file(out))
    click.echo(f"F = {state.force:.4f} N, M = {state.moment:.4g} N m, V = {state.volume * 1e6:.3f} cm^3 -> {out}")
