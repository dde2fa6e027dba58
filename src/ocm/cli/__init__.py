"""The `ocm` command line. Each command group lives in its own module here and only
wires library functions together; no physics in this package."""

from __future__ import annotations

import importlib

import click

from ocm import __version__
from ocm.errors import OcmError

# Command groups, one module each (ocm/cli/<name>.py exposing `command`).
_GROUPS = ["actuator", "lut", "fit", "robot", "experiment", "report", "hardware", "stack", "demo"]


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="ocm")
def cli() -> None:
    """Origami cylinder modules: model, lookup tables, manipulator, control, rig I/O."""


for _name in _GROUPS:
    try:
        _mod = importlib.import_module(f"ocm.cli.{_name}")
    except ModuleNotFoundError as exc:  # a group not built yet
        if exc.name != f"ocm.cli.{_name}":
            raise
        continue
    for _cmd in getattr(_mod, "COMMANDS", [getattr(_mod, "command", None)]):
        if _cmd is not None:
            cli.add_command(_cmd)


def main() -> None:
    """Entry point: library errors become a one-line message and exit code 2."""
    try:
        cli.main(standalone_mode=False)
    except click.exceptions.Abort:
        raise SystemExit(130)
    except click.ClickException as exc:
        exc.show()
        raise SystemExit(exc.exit_code)
    except OcmError as exc:
        click.echo(f"error: {exc}", err=True)
        raise SystemExit(2)
