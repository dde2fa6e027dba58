"""One meaning of ``--out`` for every command.

A command that writes one file takes ``--out FILE``: that file (its folder is created), whose name
ends in the suffix of what it writes (.png, .csv, .npz, .toml). A command
that writes several takes ``--out DIR``: a folder, created if missing, that receives its files
directly (``ocm report --out DIR`` reads the metrics that ``ocm experiment NAME --out DIR`` wrote
there). Given the other kind, the command stops before running and says which kind it wants.
"""

from __future__ import annotations

from pathlib import Path

import click


class OutPath(click.ParamType):
    """``--out FILE`` (``name="file"``; ``hint``: a file name to suggest, whose suffix the file
    must have) or ``--out DIR`` (``name="directory"``; ``hint``: what the command writes there):
    refuses the other kind."""

    def __init__(self, name: str, hint: str):
        self.name, self.hint = name, hint

    def convert(self, value, param, ctx):
        path = Path(value)
        if self.name == "directory":
            wrong = path.exists() and not path.is_dir()
            why = f"a file; this command writes several files ({self.hint}) into a folder (created if missing)"
        else:
            wrong = path.is_dir() or str(value).endswith(("/", "\\"))
            why = f"a directory; this command writes one file: give its name, e.g. {path / self.hint}"
            if not wrong and path.parent.exists() and not path.parent.is_dir():
                wrong, why = True, f"in {path.parent}, a file, not a folder"
            suffix = Path(self.hint).suffix
            if not wrong and path.suffix.lower() != suffix:
                self.fail(f"{value}: the file name must end in {suffix} (e.g. {self.hint})", param, ctx)
        if wrong:
            self.fail(f"{value} is {why}", param, ctx)
        return path


def out_file(example: str, help: str, **kw):
    """The ``--out FILE`` option (metavar FILE); ``example``: a file name for the error message."""
    return click.option("--out", "out", type=OutPath("file", example), metavar="FILE", help=help, **kw)


def out_dir(files: str, help: str, **kw):
    """The ``--out DIR`` option (metavar DIR); ``files``: what the command writes there."""
    return click.option("--out", "out", type=OutPath("directory", files), metavar="DIR", help=help, **kw)


def made_file(path: Path) -> Path:
    """``path`` with its folder created (call before writing an ``--out FILE``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def made_dir(path: Path) -> Path:
    """``path`` created (call before writing into an ``--out DIR``)."""
    path.mkdir(parents=True, exist_ok=True)
    return path
