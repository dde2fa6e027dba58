"""The `ocm` command line. Each command group lives in its own module here and only
wires library functions together; no physics in this package. Modules are imported only
when their command runs, so `ocm <command>` starts without loading the others."""

from __future__ import annotations

import importlib
import inspect
import os

import click

from ocm import __version__
from ocm.errors import OcmError

# command name -> (module under ocm.cli, attribute holding the click command)
COMMANDS = {
    "actuator": ("actuator", "command"),
    "lut": ("lut", "command"),
    "fit": ("fit", "command"),
    "robot": ("robot", "command"),
    "stack": ("stack", "command"),
    "experiment": ("experiment", "command"),
    "report": ("report", "command"),
    "emulate": ("hardware", "emulate"),
    "run": ("hardware", "run"),
    "demo": ("demo", "command"),
    "view": ("view", "command"),
    "simulate": ("simulate", "command"),
    "sweep": ("sweep", "command"),
    "gripper": ("gripper", "command"),
}


def one_line_help(cmd: click.Command) -> str:
    """The first paragraph of a command's help on one line: its entry in a command listing.

    (click's default cuts the help at its first full stop, "(paper eqs." or "Force-strain (Fig.".)"""
    paragraph = inspect.cleandoc(cmd.help or "").split("\n\n")[0]
    return " ".join(paragraph.replace("\b", "").split())


def _full_short_help(cmd: click.Command) -> click.Command:
    """Give ``cmd`` and its subcommands their :func:`one_line_help` where no short_help is set."""
    if cmd.short_help is None and cmd.help:
        cmd.short_help = one_line_help(cmd)
    for sub in getattr(cmd, "commands", {}).values():
        _full_short_help(sub)
    return cmd


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def list_commands(self, ctx):
        return list(COMMANDS)

    def get_command(self, ctx, name):
        if name not in COMMANDS:
            return None
        module, attr = COMMANDS[name]
        return _full_short_help(getattr(importlib.import_module(f"ocm.cli.{module}"), attr))


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="ocm")
def cli() -> None:
    """Origami cylinder modules: model, lookup tables, manipulator, control, rig I/O."""


#: The command line's wording of an error's remedy (:class:`ocm.errors.OcmError` ``remedy``): the
#: library names a Python argument, the command line the flag or command that does the same.
REMEDIES = {
    "clamp": "give --clamp to clamp the query to the table (the output then says 'clamped'), or build a LUT "
             "with a larger grid (ocm lut build --help)",
    "saturate": "give --saturate to treat the strain limits as hard stops",
    "hall_clamp": "recalibrate the Hall sensor (ocm fit hall) and update the rig config's calibration",
}


def cli_message(exc: OcmError) -> str:
    """The message of a library error for the command line: its remedy in the CLI's words."""
    if exc.remedy is None:
        return str(exc)
    text = REMEDIES.get(exc.remedy[0])
    return f"{exc.message}; {text}" if text else exc.message


def main() -> None:
    """Entry point: library errors become a one-line message and exit code 2."""
    # no pydantic plugins in the CLI (ocm uses none): spares a scan of every installed package's
    # metadata at start-up; a value the user set is kept
    os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")
    # one OpenBLAS thread (numpy is imported after this, by the command): ocm's linear algebra is
    # small matrices (3x3 to 6x6 per point, banded truss solves), too small for OpenBLAS to split,
    # while its pool's idle thread spins about 0.1 s CPU at start-up (a single query took 0.44 s CPU
    # against 0.34 s); its kernels' parallelism is ocm.threads'. As dask gives its workers; a value
    # the user set is kept
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        cli.main(standalone_mode=False)
    except click.exceptions.Abort:
        raise SystemExit(130) from None
    except click.ClickException as exc:
        exc.show()
        raise SystemExit(exc.exit_code) from None
    except OcmError as exc:
        click.echo(f"error: {cli_message(exc)}", err=True)
        raise SystemExit(2) from None
