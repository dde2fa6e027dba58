"""numba is loaded only when a kernel runs compiled: a single query runs the kernels' Python
source (the same source numba compiles) and agrees with the compiled kernels; the coefficient
cache of a cached LUT gives the coefficients the nodal data give."""

from __future__ import annotations

import ast
import json
import multiprocessing
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ocm
from ocm import compiling

SRC = Path(ocm.__file__).parent


def test_only_compiling_imports_numba():
    """Kernel modules declare kernels with ocm.compiling's njit/register_jitable, so that
    importing them does not import numba (and compile_all can swap every declaration)."""
    bad = []
    for path in SRC.rglob("*.py"):
        if path.name == "compiling.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            if any(n == "numba" or n.startswith("numba.") for n in names):
                bad.append(f"{path.relative_to(SRC)}:{node.lineno}")
    assert not bad, bad


def test_single_queries_do_not_load_numba_and_agree_with_the_compiled_kernels(tmp_path):
    """`ocm robot fk`, `ocm robot ik` and `ocm lut query` on one point, in a fresh process: numba is
    never imported, the process has no thread but its own (the CLI asks OpenBLAS for one thread
    before numpy loads; a value the caller set is kept), and the results (the kernels' Python
    source) equal this process's compiled kernels to rounding (numba fuses multiply-adds)."""
    from ocm.design import PAPER
    from ocm.lut import default_lut
    from ocm.robot.model import Robot

    lut = default_lut(PAPER, progress=False)
    lut.save(tmp_path / "paper.npz")
    robot = Robot("paper", lut=lut)
    want = robot.fk(np.array([1000.0, 2000.0, 4000.0]))
    target = ",".join(repr(float(v)) for v in want.position)
    runs = [["ocm", "robot", "fk", "--pressures", "1000,2000,4000", "--json"],
            ["ocm", "robot", "ik", "--target", target, "--json"],
            ["ocm", "lut", "query", str(tmp_path / "paper.npz"), "--force", "1", "--strain", "0.1", "--json"]]
    code = ("import contextlib, io, json, sys\nfrom ocm.cli import main\nout = []\n"
            f"for argv in {runs!r}:\n"
            "    sys.argv, buf = argv, io.StringIO()\n"
            "    with contextlib.redirect_stdout(buf):\n"
            "        try:\n            main()\n        except SystemExit as e:\n            assert not e.code, e.code\n"
            "    out.append(json.loads(buf.getvalue()))\n"
            "print(json.dumps({'numba': 'numba' in sys.modules, 'out': out, 'threads': "
            "len(os.listdir('/proc/self/task')), 'blas': os.environ['OPENBLAS_NUM_THREADS']}))\n")
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    r = subprocess.run([sys.executable, "-c", "import os\n" + code], capture_output=True, text=True,
                       timeout=120, env={**env, "OCM_COMPILE_NOTICE": "0"})
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["numba"] is False and got["threads"] == 1 and got["blas"] == "1"
    fk, ik, query = got["out"]
    assert compiling.loaded()  # this process ran the compiled kernels
    assert np.allclose(fk["position_world_m"], want.position, rtol=0, atol=1e-12)
    assert np.allclose(ik["pressures_Pa"], [1000.0, 2000.0, 4000.0], rtol=0, atol=1e-3)
    assert query["pressure_Pa"] == pytest.approx(float(lut.pressure(1.0, 0.1).value), rel=1e-12, abs=1e-9)


def test_python_source_of_a_kernel_agrees_with_its_compiled_form():
    """A kernel's Python source against its dispatcher, in this process: LUT queries of eqs. 24,
    36, the forward force and eq. 25 at random points of the default table."""
    from ocm import lut_kernels as lk
    from ocm.design import PAPER
    from ocm.lut import default_lut

    lut = default_lut(PAPER, progress=False)
    B, row = lut.packed
    LM = row[None]
    rng = np.random.default_rng(3)
    for _ in range(50):
        F, P, e = rng.uniform(-5, 20), rng.uniform(0, 30e3), rng.uniform(-0.5, 0.5)
        s, M = PAPER.l0_m * (1 + rng.uniform(-0.3, 0.3)), rng.uniform(0, 0.02)
        for kernel, args in ((lk.strain, (F, P)), (lk.pressure, (F, e)), (lk.force, (e, P)),
                             (lk.phi, (M, s, P))):
            want = kernel(LM, 0, B, *args)
            got = kernel.py_func(LM, 0, B, *args)
            assert np.allclose(got, want, rtol=1e-12, atol=1e-12), (kernel, args, got, want)


def test_pack_cache_gives_the_packed_tables(tmp_path, monkeypatch):
    """A LUT file in the cache directory: the first load packs it and writes the pack cache, the
    second memory-maps it (identical blob and row, read-only, and the same queries); a damaged
    entry is packed afresh; a LUT file elsewhere leaves no cache."""
    from ocm import lut_kernels as lk
    from ocm.design import PAPER
    from ocm.lut import ActuatorLUT, default_lut

    monkeypatch.setenv("OCM_CACHE", str(tmp_path))
    path = tmp_path / "t.npz"
    default_lut(PAPER, progress=False).save(path)
    first = ActuatorLUT.load(path)
    entries = sorted((tmp_path / "t.npz.pack").glob("*.npy"))
    assert [e.name.split("-")[-1] for e in entries] == ["blob.npy", "row.npy"]
    second = ActuatorLUT.load(path)
    assert isinstance(second.packed[0].base, np.memmap) and not second.packed[0].flags.writeable
    fresh = lk.pack(second)  # from the nodal data
    assert np.array_equal(second.packed[0], fresh[0]) and np.array_equal(second.packed[1], fresh[1])
    assert np.array_equal(first.packed[0], fresh[0])
    assert float(second.strain(1.0, 1e4).value) == float(first.strain(1.0, 1e4).value)
    entries[0].write_bytes(b"\x93NUMPY damaged")
    third = ActuatorLUT.load(path)
    assert np.array_equal(third.packed[0], fresh[0])
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    default_lut(PAPER, progress=False).save(outside / "u.npz")
    ActuatorLUT.load(outside / "u.npz")
    assert sorted(f.name for f in outside.iterdir()) == ["u.npz"]


def test_compile_all_leaves_no_declaration_in_any_module():
    """After the kernels are compiled every ocm module holds numba's dispatchers for the kernels,
    the threaded batches' kernel among them (it must release the GIL to run on the pool)."""
    import numba

    import ocm.robot.fast as fast
    import ocm.robot.fast_ik as fast_ik

    compiling.compile_all()
    left = [f"{name}.{key}" for name, module in list(sys.modules.items()) if name.startswith("ocm")
            for key, value in vars(module).items()
            if isinstance(value, compiling.Kernel)]
    assert not left, left
    for kernel in (fast.fk_batch, fast_ik.ik_batch):
        assert isinstance(kernel, numba.core.registry.CPUDispatcher) and kernel.targetoptions["nogil"]


def test_kernels_called_with_constants_compile_once_for_the_plain_types():
    """A kernel called from kernels with different constants (3, 5, True) compiles one machine code
    for int64 / bool, not one per constant; a kernel that needs the constant (a tuple index) gets
    the literal, and both give the values of their Python source."""
    compiling.compile_all()

    @compiling.njit
    def times(a, n, flag):
        return a * n if flag else -a

    @compiling.njit
    def pick(t, i):
        return t[i]

    @compiling.njit
    def caller(a):
        return times(a, 3, True) + times(a, 5, True) + times(a, 5, False) + pick((1, 2.5), 1)

    assert caller(2.0) == 2.0 * 3 + 2.0 * 5 - 2.0 + 2.5
    assert [str(t) for t in times.signatures[0]] == ["float64", "int64", "bool"] and len(times.signatures) == 1
    assert len(pick.signatures) == 1 and "Literal" in str(pick.signatures[0][1])


def test_read_only_loads_use_the_compiled_signature_of_writable_ones():
    """An external force or a mass given as a read-only array (a broadcast view, as the references
    pass them) runs the machine code compiled for writable arrays: no new signature, same figures."""
    from ocm.lut import default_lut
    from ocm.robot import fast
    from ocm.robot.model import Robot

    robot = Robot("paper", lut=default_lut)
    P = np.array([[1000.0, 2000.0, 4000.0], [0.0, 3000.0, 0.0]])
    f = np.array([0.0, 0.1, -0.2])
    want = robot.fk(P, f_ext=np.tile(f, (2, 1)))
    forces = robot.column_forces(want.su, 0.1, f_ext=f)
    n_fk, n_forces = len(fast.fk_batch.signatures), len(fast.forces_batch.signatures)
    got = robot.fk(P, f_ext=np.broadcast_to(f, (2, 3)))
    mass = np.broadcast_to(np.array(0.1), ())
    read_only = robot.column_forces(want.su, mass, f_ext=np.broadcast_to(f, (3,)))
    assert (len(fast.fk_batch.signatures), len(fast.forces_batch.signatures)) == (n_fk, n_forces)
    np.testing.assert_array_equal(got.position, want.position)
    for a, b in zip(read_only, forces):
        np.testing.assert_array_equal(a, b)


def test_warm_up_lanes_of_the_demo_are_lanes_and_unknown_ones_are_refused():
    """`python -m ocm.warm --demo` / `--after-demo` warm complementary subsets of every lane; a lane
    name that does not exist is refused with the list of lanes (nothing compiled)."""
    from ocm import warm

    assert set(warm.DEMO) < set(warm.LANES) and set(warm.AFTER_ACTUATOR) <= set(warm.DEMO)
    with pytest.raises(ValueError, match="unknown warm-up lanes \\['nope'\\]: the lanes are inverse, fk, holding, stack"):
        warm.warm(progress=False, lanes=("fk", "nope"))
    r = subprocess.run([sys.executable, "-m", "ocm.warm", "--all"], capture_output=True, text=True)
    assert r.returncode != 0 and "allowed: one of --demo, --after-demo" in r.stderr
    assert set(warm.OPTIONS["--demo"]) | set(warm.OPTIONS["--after-demo"]) == set(warm.LANES)
    assert not set(warm.OPTIONS["--demo"]) & set(warm.OPTIONS["--after-demo"])


def test_warm_up_processes_take_every_lane_once():
    """Two processes of a warm-up take the lanes from one shared count: every lane asked for runs
    exactly once (here or in the worker), and no other."""
    from ocm import warm

    times = warm.warm(progress=False, jobs=2, lanes=("stack", "queries"), with_actuator=False)
    assert sorted(times) == ["queries", "stack"]
    assert all(wall > 0 and cpu > 0 for wall, cpu in times.values())
    taken = multiprocessing.get_context("spawn").Value("i", 1)  # another process has taken the first lane
    warm._share(taken)
    assert list(warm._take(("stack", "queries"), False)) == ["queries"] and taken.value == 3


def test_a_failing_lane_leaves_no_lane_for_the_other_processes(monkeypatch):
    """A lane that fails raises, and the shared count is pushed past the queue: the other
    processes stop after their present lane instead of running every lane left first."""
    from ocm import warm

    def broken():
        raise RuntimeError("lane broke")

    monkeypatch.setitem(warm.LANES, "broken", broken)
    taken = multiprocessing.get_context("spawn").Value("i", 0)
    warm._share(taken)
    with pytest.raises(RuntimeError, match="lane broke"):
        warm._take(("broken", "stack", "queries"), False)
    assert taken.value >= 3


def test_a_lanes_coarse_table_is_built_without_numba_and_equals_the_compiled_build(tmp_path):
    """A warm-up lane builds its coarse table with the actuator model's Python source (numba not
    loaded: no lane waits for the actuator model's kernels to compile), and gets the table the
    compiled kernels build: the same arrays, the same values."""
    from ocm import warm

    code = ("import sys, numpy as np, ocm; from ocm import compiling, warm; lut = warm._coarse_lut(ocm.PAPER); "
            "assert not compiling.loaded(), 'numba loaded'; "
            "np.savez(sys.argv[1], **{k: v for n, t in lut._t.items() for k, v in t.arrays(n).items()})")
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "lut.npz")], check=True)
    compiling.compile_all()  # here the compiled kernels build it
    lut = warm._build_coarse(ocm.PAPER)
    want = {k: v for n, t in lut._t.items() for k, v in t.arrays(n).items()}
    got = np.load(tmp_path / "lut.npz")
    assert sorted(got.files) == sorted(want)
    for k, v in want.items():
        np.testing.assert_allclose(got[k], v, rtol=1e-9, atol=1e-9 * np.abs(v).max(), err_msg=k)
        assert got[k].dtype == v.dtype and got[k].shape == v.shape, k


def test_the_loop_vectorizer_is_off_unless_numba_loop_vectorize_is_set():
    """The kernels compile without LLVM's loop vectorizer (:mod:`ocm.compiling`'s doc: 12 % of the
    compile time, no run time); ``NUMBA_LOOP_VECTORIZE`` set by the user wins."""
    code = "from ocm import compiling; compiling.compile_all(); import numba; print(numba.config.LOOP_VECTORIZE)"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_LOOP_VECTORIZE"}
    off = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    on = subprocess.run([sys.executable, "-c", code], env={**env, "NUMBA_LOOP_VECTORIZE": "1"},
                        capture_output=True, text=True, check=True)
    assert (off.stdout.strip(), on.stdout.strip()) == ("0", "1")


def test_copy_into_copies_and_refuses_a_destination_a_reshape_would_copy():
    """``copy_into`` (the kernels' array copy) writes every element, compiled and in Python; a
    non-contiguous destination, where a reshape would write into a copy, is refused."""
    a, src = np.zeros((2, 3, 4)), np.arange(12.0).reshape(3, 4)
    compiled = compiling.njit(lambda d, s: compiling.copy_into(d, s))
    compiling.copy_into(a[0], src)
    compiled(a[1], src)
    np.testing.assert_array_equal(a, [src, src])
    with pytest.raises(ValueError, match="two C-contiguous arrays of one size"):
        compiling.copy_into(np.zeros((3, 8))[:, :4], src)
