"""The import graph of ``src/ocm`` runs one way, and no module imports another's private names.

Every module is parsed with :mod:`ast` (nothing is imported), and every ``import`` statement
counts, including those inside functions and ``if TYPE_CHECKING:`` blocks.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

# The layers, lowest first. A module may import from its own layer and from any layer below
# it, never from a layer above. A layer of several columns holds siblings: a column does not
# import another column of its layer (the control loop drives any backend through the plant
# interface, and no backend uses controller code). A module belongs to the entry of the
# longest prefix of its dotted name (the entry "ocm" names the package itself, not its
# submodules: a new module must be given a layer).
#   foundation:  the `ocm` package itself (version constants; its facade names are loaded
#                by importlib on first use, not imported), errors, configuration files,
#                compile notices, the thread pool, data files, the metrics (eqs. 37-43),
#                float records
#   geometry:    the design, one layer, the element kernels and the compiled point loops
#   energy:      the truss potential (eqs. 3, 5-8, 16-19)
#   actuator:    the per-layer OCM model, its plots, the full N-layer stack (a LUT source)
#   tables:      lookup tables and their compiled evaluation
#   robot:       kinematics, statics, FK / IK, workspace, the one-segment model
#   calibration: fits of the models to measurements (uses the robot for `ocm fit robot`)
#   plant:       the interface every backend implements
#   control | backends: estimation, controllers, references, the fixed-rate loop |
#                the digital twin, the serial rig and its emulator
#   experiments: the paper's experiments on any backend, the rig set-up, the report
#   sweep:       design sweeps and seed batches over the library's functions, on dask
#   entry:       the CLI, the install-time warm-up
LAYERS: list[list[tuple[str, ...]]] = [
    [("ocm", "ocm.errors", "ocm.config", "ocm.compiling", "ocm.threads", "ocm.datafiles", "ocm.metrics",
      "ocm.records")],
    [("ocm.design", "ocm.layer", "ocm.elements", "ocm.kernels")],
    [("ocm.energy",)],
    [("ocm.actuator", "ocm.plots", "ocm.stack")],
    [("ocm.lut", "ocm.lut_kernels"), ("ocm.gripper",)],
    [("ocm.robot",)],
    [("ocm.calibration",), ("ocm.dynamics",)],
    [("ocm.plant",)],
    [("ocm.control",), ("ocm.twin", "ocm.hardware")],
    [("ocm.experiments",)],
    [("ocm.viewer",), ("ocm.sweep",)],
    [("ocm.cli", "ocm.warm")],
]


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted((SRC / "ocm").rglob("*.py")):
        parts = path.relative_to(SRC).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def layer_of(module: str) -> tuple[int, int]:
    """(layer, column) of ``module`` in :data:`LAYERS`."""
    best, where = -1, None
    for i, columns in enumerate(LAYERS):
        for j, prefixes in enumerate(columns):
            for p in prefixes:
                if (module == p or (p != "ocm" and module.startswith(p + "."))) and len(p) > best:
                    best, where = len(p), (i, j)
    if where is None:
        raise AssertionError(f"{module} is in no layer of tests/test_layering.py: add it to LAYERS")
    return where


def allowed(module: str, target: str) -> bool:
    """May ``module`` import ``target``?"""
    (i, j), (k, m) = layer_of(module), layer_of(target)
    return k < i or (k == i and m == j)


def imports(module: str, source: str | None = None, package: str | None = None):
    """(line, imported module, imported name or None) of every ocm import in ``module`` (or in
    ``source``, as if it were ``module`` of ``package``); a ``from package import name``
    naming a submodule counts as an import of that submodule."""
    if source is None:
        path = MODULES[module]
        source = path.read_text(encoding="utf-8")
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "ocm":
                    yield node.lineno, alias.name, None
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "ocm":
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                yield (node.lineno, sub, None) if sub in MODULES else (node.lineno, target, alias.name)


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_every_module_has_a_layer():
    assert len(MODULES) > 50  # the source tree was found
    for module in MODULES:
        layer_of(module)


def test_imports_run_one_way():
    upward = set()
    for module in MODULES:
        for line, target, _ in imports(module):
            if target not in MODULES:
                upward.add(f"{module}:{line} imports {target}, which does not exist")
            elif not allowed(module, target):
                upward.add(f"{module}:{line} (layer {layer_of(module)}) imports {target} "
                              f"(layer {layer_of(target)}: above, or a sibling column)")
    assert not upward, "upward imports:\n" + "\n".join(sorted(upward))


def test_no_private_imports_across_modules():
    found = []
    for module in MODULES:
        for line, target, name in imports(module):
            if name is not None and _private(name) and target != module:
                found.append(f"{module}:{line} imports {name} from {target}")
    assert not found, "private names imported from another module:\n" + "\n".join(found)


def test_no_private_attributes_of_imported_modules():
    """``from ocm import kernels`` then ``kernels._x``: the same private reach by another path."""
    found = []
    for module in MODULES:
        path = MODULES[module]
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        bound = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "ocm":
                for alias in node.names:
                    if f"{node.module}.{alias.name}" in MODULES:
                        bound[alias.asname or alias.name] = f"{node.module}.{alias.name}"
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.split(".")[0] == "ocm" and alias.asname:
                        bound[alias.asname] = alias.name
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in bound and _private(node.attr) and bound[node.value.id] != module):
                found.append(f"{module}:{node.lineno} uses {bound[node.value.id]}.{node.attr}")
    assert not found, "private attributes of other modules:\n" + "\n".join(found)


def test_the_checks_see_a_violation():
    """The parser resolves relative, submodule and in-function imports, and ranks them (else
    the checks above could pass on a graph they never read)."""
    src = ("import ocm.robot\n"
           "def f():\n    from ..control import loop\n    from ocm import kernels\n"
           "    from ocm.lut.table import _x\n")
    got = list(imports("ocm.robot.fake", src, "ocm.robot"))
    assert got == [(1, "ocm.robot", None), (3, "ocm.control.loop", None), (4, "ocm.kernels", None),
                   (5, "ocm.lut.table", "_x")]
    assert allowed("ocm.robot.fake", "ocm.kernels") and not allowed("ocm.robot.fake", "ocm.control.loop")
    assert allowed("ocm.twin.plant", "ocm.hardware.board") and allowed("ocm.twin.plant", "ocm.plant")
    assert not allowed("ocm.twin.plant", "ocm.control.estimator")
    assert not allowed("ocm.control.loop", "ocm.twin")
    with pytest.raises(AssertionError, match="ocm.unplaced is in no layer"):
        layer_of("ocm.unplaced")
