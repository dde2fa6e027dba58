"""The README's "Python API" block runs as written (doctest) and `import ocm` stays light."""

import doctest
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_api_block_runs(tmp_path, monkeypatch):
    text = README.read_text()
    block = text.split("## Python API", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(tmp_path)  # the experiment writes under out/
    test = doctest.DocTestParser().get_doctest(block, {}, "README Python API", str(README), 0)
    assert len(test.examples) >= 8
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    runner.run(test, out=lambda s: print(s, end=""))
    assert runner.failures == 0 and runner.tries == len(test.examples)
    assert (tmp_path / "out" / "api").is_dir()


def test_import_ocm_loads_nothing_heavy_until_used():
    code = ("import sys, ocm; heavy = [m for m in ('numpy', 'numba', 'scipy', 'ocm.lut', 'ocm.robot') "
            "if m in sys.modules]; print(heavy); ocm.Design; print('ocm.design' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "[]" and out[1] == "True"
    import ocm

    assert set(ocm.__all__) <= set(dir(ocm))
    for name in ("Design", "Actuator", "build_lut", "load_lut", "Robot", "Stack", "run_experiment", "twin_setup"):
        assert getattr(ocm, name).__name__ == name


def test_ocm_robot_names_are_imported_on_first_use():
    code = ("import sys, ocm.robot; print([m for m in ('numpy', 'ocm.robot.model', 'ocm.robot.config') "
            "if m in sys.modules]); ocm.robot.IKResult; print('ocm.robot.model' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "[]" and out[1] == "True"
    import ocm.robot
    from ocm.robot import config, model, workspace

    assert set(ocm.robot.__all__) <= set(dir(ocm.robot))
    assert (ocm.robot.Robot, ocm.robot.IKResult, ocm.robot.load_robot, ocm.robot.sweep) == (
        model.Robot, model.IKResult, config.load_robot, workspace.sweep)
    with pytest.raises(AttributeError, match="no attribute 'ik_solver'"):
        ocm.robot.ik_solver  # noqa: B018
