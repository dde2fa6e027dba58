"""Every command's --help runs, and every command listing shows a full one-line help (not one
cut at its first full stop, as click's default does with "(paper eqs." or "(Fig.")."""

import re

import click
from click.testing import CliRunner

from ocm.cli import cli, one_line_help

ABBREVIATIONS = ("eq.", "eqs.", "Fig.", "Figs.", "e.g.", "i.e.", "vs.", "cf.")


def _walk(cmd, path):
    ctx = click.Context(cli)
    yield path, cmd
    if isinstance(cmd, click.Group):
        for name in cmd.list_commands(ctx):
            yield from _walk(cmd.get_command(ctx, name), path + [name])


def _complete(text: str) -> bool:
    return (text.count("(") == text.count(")") and text.count("[") == text.count("]")
            and text.endswith((".", ")")) and not text.endswith(ABBREVIATIONS) and not text.endswith(":"))


def test_one_line_help_keeps_the_first_paragraph():
    cmd = click.Command("x", help="The OCM actuator model (paper eqs. 1-23).\n\nMore text.")
    assert one_line_help(cmd) == "The OCM actuator model (paper eqs. 1-23)." and _complete(one_line_help(cmd))
    cut = cmd.get_short_help_str()  # click's default, which the CLI replaces
    assert cut == "The OCM actuator model (paper eqs." and not _complete(cut)


def test_every_command_has_a_full_one_line_help():
    commands = list(_walk(cli, []))
    assert len(commands) > 25  # every group and its subcommands
    for path, cmd in commands[1:]:
        r = CliRunner().invoke(cli, [*path, "--help"])
        assert r.exit_code == 0, (path, r.output)
        line = cmd.get_short_help_str(limit=45)
        assert line == one_line_help(cmd) and _complete(line), (path, line)
    # every listing shows its commands' help in full (joined over wrapped lines)
    listing = CliRunner().invoke(cli, ["--help"]).output
    flat = " ".join(listing.split())
    for path, cmd in commands[1:]:
        parent_help = " ".join(CliRunner().invoke(cli, [*path[:-1], "--help"]).output.split())
        assert re.search(re.escape(path[-1]) + r"\s+" + re.escape(one_line_help(cmd)), parent_help), path
    assert "The OCM actuator model (paper eqs. 1-23)." in flat


def test_a_compile_at_run_time_prints_one_notice(tmp_path):
    """A kernel compiled at run time (here: a fresh NUMBA_CACHE_DIR) says so on stderr, once."""
    import os
    import subprocess
    import sys

    code = ("import numpy as np; from ocm import lut_kernels as lk; "
            "lk.flat_args(1.0); import ocm.kernels as k; k.sinc_half(0.3); k.sinc_half(0.2)")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "OCM_COMPILE_NOTICE": "1"}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("ocm: compiling numba kernels for first use") == 1
    assert "ocm.kernels.sinc_half" in r.stderr
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "compiling" not in r.stderr  # loaded from the cache: no notice
