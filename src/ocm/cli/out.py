"""One meaning of ``--out`` for every command.

A command that writes one file takes ``--out FILE``: that file (its folder is created). A command
that writes several takes ``--out DIR``: a folder, created if missing, that receives its files
directly (``ocm report --out DIR`` reads the metrics that ``ocm experiment NAME --out DIR`` wrote
there). Given the other kind, the command stops before running and says which kind it wants.
"""

from __future__ import annotations

from pathlib import Path

import click


class OutFile(click.ParamType):
    """``--out FILE``: the one file a command writes (``example``: a name to suggest)."""

    name = "file"

    def __init__(self, example: str):
        self.example = example

    def convert(self, value, param, ctx):
        path = Path(value)
        if path.is_dir() or str(value).endswith(("/", "\\")):
            self.fail(f"{value} is a directory; this command writes one file: give its name, e.g. "
                      f"{path / self.example}", param, ctx)
        if path.parent.exists() and not path.parent.is_dir():
            self.fail(f"{value}: {path.parent} is a file, not a folder", param, ctx)
        return path


class OutDir(click.ParamType):
    """``--out DIR``: the folder a command writes its files into (``files``: what it writes)."""

    name = "directory"

    def __init__(self, files: str):
        self.files = files

    def convert(self, value, param, ctx):
        path = Path(value)
        if path.exists() and not path.is_dir():
            self.fail(f"{value} is a file; this command writes several files ({self.files}) into a folder: "
                      f"give a folder (created if missing)", param, ctx)
        return path


def out_file(example: str, help: str, **kw):
    """The ``--out FILE`` option (metavar FILE); ``example``: a file name for the error message."""
    return click.option("--out", "out", type=OutFile(example), metavar="FILE", help=help, **kw)


def out_dir(files: str, help: str, **kw):
    """The ``--out DIR`` option (metavar DIR); ``files``: what the command writes there."""
    return click.option("--out", "out", type=OutDir(files), metavar="DIR", help=help, **kw)


def made_file(path: Path) -> Path:
    """``path`` with its folder created (call before writing an ``--out FILE``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def made_dir(path: Path) -> Path:
    """``path`` created (call before writing into an ``--out DIR``)."""
    path.mkdir(parents=True, exist_ok=True)
    return path
