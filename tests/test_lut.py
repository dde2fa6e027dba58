"""Lookup tables (ocm.lut): accuracy against the forward model, monotonicity handling,
ranges and clamping, the file format and its validation, the CLI."""

import json
import math
import sys
import warnings

import numpy as np
import pytest
from click.testing import CliRunner

import ocm
from ocm import lut as lutmod
from ocm.actuator import Actuator
from ocm.cli import cli
from ocm.design import PAPER
from ocm.errors import DataError, DesignError, RangeError
from ocm.lut import ActuatorLUT, LUTGrid, MonotonicityWarning, Query, build_lut, default_lut
from ocm.lut import build as lutbuild
from ocm.lut import cache as lutcache
from ocm.lut import grid as lutgrid
from ocm.lut.query import OPERATING_TOL

SMALL = LUTGrid(n_strain=33, pressure_step_Pa=10e3, n_force=33, n_bend_strain=9, n_bend_angle=9,
                bend_pressure_step_Pa=20e3, n_bend_moment=9)


@pytest.fixture(scope="session")
def act():
    return Actuator(PAPER)


@pytest.fixture(scope="session")
def lut(tmp_path_factory):
    """The default LUT of the paper design, through default_lut with a private cache."""
    cache = tmp_path_factory.mktemp("cache")
    mp = pytest.MonkeyPatch()
    mp.setenv("OCM_CACHE", str(cache))
    lutcache._MEMO.clear()
    t = default_lut(PAPER, progress=False)
    mp.undo()
    return t


@pytest.fixture(scope="session")
def small():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the coarse test grid trips the accuracy self-check
        return build_lut(PAPER, SMALL, progress=False)


@pytest.fixture(scope="session")
def small_file(small, tmp_path_factory):
    path = tmp_path_factory.mktemp("lut") / "small.lut.npz"
    small.save(path)
    return path


# ------------------------------------------------------------------ acceptance: accuracy
def test_strain_round_trip_on_10k_random_points(lut, act):
    rng = np.random.default_rng(11)
    e = rng.uniform(*lut.strain_range, 10_000)
    p = rng.uniform(*lut.pressure_range, 10_000)
    F = act.force(e, p)
    q = lut.strain(F, p)
    assert q.inside.all()
    st = act.axial(q.value, p)
    assert np.max(np.abs(st.force - F)) <= 1e-3  # |F_A(F_A*(F, P), P) - F| (N)
    # direct root solve on the forward model (Newton from the true root's neighbourhood)
    root = q.value.copy()
    for _ in range(4):
        s = act.axial(np.clip(root, *lut.strain_range), p)
        root = root - (s.force - F) / (s.dforce_dl * PAPER.l0_m)
    assert np.max(np.abs(root - e)) < 1e-9  # the sampled strain is the root
    assert np.max(np.abs(q.value - root)) <= 1e-4
    assert np.max(np.abs(lut.force(e, p).value - F)) <= 1e-4


def test_pressure_round_trip(lut, act):
    rng = np.random.default_rng(12)
    e = rng.uniform(*lut.pressure_strain_range, 3000)
    p = rng.uniform(*lut.pressure_range, 3000)
    F = act.force(e, p)
    q = lut.pressure(F, e)
    assert q.inside.all()
    assert np.max(np.abs(act.force(e, q.value) - F)) <= 1e-3
    assert np.max(np.abs(q.value - p)) <= 0.1  # Pa


def test_bending_round_trip_on_10k_random_points(lut, act):
    rng = np.random.default_rng(13)
    e0 = rng.uniform(lut._be[0], lut._be[2], 10_000)
    s = PAPER.l0_m * (1 + e0)
    phi = rng.uniform(0.0, lut._bw[2], 10_000) * s / PAPER.ring_radius
    P = rng.uniform(lut._bp[0], lut._bp[2], 10_000)
    M = act.bend(phi, s, P).moment
    q = lut.phi(M, s, P)
    assert q.inside.all()
    assert np.max(np.abs(act.bend(q.value, s, P).moment - M)) <= 1e-5  # N m
    assert np.max(np.abs(q.value - phi)) <= 1e-4  # rad (the moment increases with phi: phi is the root)
    assert np.max(np.abs(lut.moment(phi, s, P).value - M)) <= 1e-5


def test_default_grid_covers_0_40_kPa_and_the_feasible_strains(lut):
    assert lut.pressure_range == (0.0, 40e3)
    assert lut.strain_range[0] == pytest.approx(-0.99) and lut.strain_range[1] == pytest.approx(PAPER.eps_star)
    assert lut.meta["notes"] == []  # monotone everywhere: nothing cut
    assert all(v <= lutmod.TOLERANCES[k] for k, v in lut.meta["selfcheck"].items())


# ------------------------------------------------------------------ API semantics
def test_scalar_path_matches_vector_path_and_types(lut):
    rng = np.random.default_rng(3)
    P = rng.uniform(0, 40e3, 50)
    F = lut.force(rng.uniform(*lut.strain_range, 50), P).value
    F[0], P[0] = float(lut.force_range(40e3)[0]), 40e3  # the last nodes (t = 1)
    v = lut.strain(F, P).value
    for k in range(50):
        q = lut.strain(float(F[k]), float(P[k]))
        assert isinstance(q, Query) and isinstance(q.value, float) and q.inside is True
        assert q.value == pytest.approx(v[k], abs=1e-13)
    z = lut.strain(np.array(10.0), np.array(1e4))
    assert np.ndim(z.value) == 0 and np.ndim(z.inside) == 0
    assert isinstance(lut.strain(np.float64(10.0), 1e4).value, float)
    e = lut.strain(F, P).value
    for name, vec, sc in (
        ("force", lut.force(e, P).value, [lut.force(float(a), float(b)).value for a, b in zip(e, P)]),
        ("pressure", lut.pressure(F, e).value, [lut.pressure(float(a), float(b)).value for a, b in zip(F, e)]),
    ):
        assert np.allclose(vec, sc, rtol=0, atol=1e-9), name
    s = np.full(50, 0.05)
    phi = rng.uniform(0, 2.0, 50)
    Pb = np.where(np.arange(50) % 2, P, 0.0)  # on and off a pressure node
    M = lut.moment(phi, s, Pb).value
    assert np.allclose(M, [lut.moment(float(a), 0.05, float(b)).value for a, b in zip(phi, Pb)], atol=1e-13)
    ph = lut.phi(M, s, Pb).value
    assert np.allclose(ph, [lut.phi(float(a), 0.05, float(b)).value for a, b in zip(M, Pb)], atol=1e-12)
    assert np.allclose(ph, phi, atol=1e-4)


def test_dstrain_is_the_derivative_of_strain(lut):
    F, P = 8.0, 17e3
    dF, dP = lut.dstrain(F, P).value
    hF, hP = 1e-4, 1.0
    assert dF == pytest.approx((lut.strain(F + hF, P).value - lut.strain(F - hF, P).value) / (2 * hF), rel=1e-6)
    assert dP == pytest.approx((lut.strain(F, P + hP).value - lut.strain(F, P - hP).value) / (2 * hP), rel=1e-6)
    vF, vP = lut.dstrain(np.array([F, 3.0]), np.array([P, 5e3])).value
    assert vF[0] == pytest.approx(dF, rel=1e-12) and vP[0] == pytest.approx(dP, rel=1e-12)
    # the chain rule through the forward map: d eps/dF = 1 / (dF/deps)
    e = lut.strain(F, P).value
    h = 1e-6
    slope = (lut.force(e + h, P).value - lut.force(e - h, P).value) / (2 * h)
    assert dF == pytest.approx(1 / slope, rel=1e-5)
    # outside with clamp: the clamped map is flat
    assert lut.dstrain(F, 50e3, clamp=True).value[1] == 0.0
    with pytest.raises(RangeError):
        lut.dstrain(F, 50e3)


def test_outside_the_table_raises_by_default_and_clamps_on_request(small):
    with pytest.raises(RangeError, match=r"force 100 N at pressure 10000 Pa .*covers force \[-7\.2.*17\.1.* N"):
        small.strain(100.0, 10e3)
    with pytest.raises(RangeError, match=r"pressure range is \[0, 40000\] Pa"):
        small.strain(5.0, 50e3)
    with pytest.raises(RangeError, match=r"1 of 3 queries outside"):
        small.strain(np.array([1.0, 2.0, 100.0]), 10e3)
    with pytest.raises(RangeError, match="finite"):
        small.strain(math.nan, 10e3)
    with pytest.raises(RangeError, match="finite"):
        small.strain(math.nan, 10e3, clamp=True)
    q = small.strain(100.0, 10e3, clamp=True)
    assert q.inside is False and q.value == pytest.approx(small.strain_range[0])
    q = small.strain(np.array([1.0, 100.0, -100.0]), 10e3, clamp=True)
    assert q.inside.tolist() == [True, False, False]
    assert q.value[1:].tolist() == pytest.approx(list(small.strain_range))
    with pytest.raises(RangeError, match=r"strain 3 at pressure"):
        small.force(3.0, 0.0)
    assert small.force(3.0, 0.0, clamp=True).inside is False
    with pytest.raises(RangeError, match=r"pressures \[0, 40000\] Pa give force"):
        small.pressure(100.0, 0.0)
    assert small.pressure(100.0, 0.0, clamp=True).value == 40e3
    with pytest.raises(RangeError, match=r"moment 10 N m at backbone length 0.04 m .*covers moment \[0, "):
        small.phi(10.0, 0.04)
    with pytest.raises(RangeError, match=r"backbone length s in \["):
        small.phi(0.01, 1.0)
    with pytest.raises(RangeError, match=r"bending angle 3 rad .*covers phi in \[0, "):
        small.moment(3.0, 0.04)
    q = small.phi(np.array([0.01, 10.0]), 0.04, clamp=True)
    assert q.inside.tolist() == [True, False]
    assert q.value[1] == pytest.approx(small._bw[2] * 0.04 / PAPER.ring_radius)
    assert small.phi(-0.01, 0.04, clamp=True).value == 0.0


def test_force_limits_restrict_strain_queries():
    t = build_lut(PAPER, LUTGrid(n_strain=17, pressure_step_Pa=20e3, n_force=17, bending=False,
                                 force_min_N=-5.0, force_max_N=20.0), progress=False, selfcheck=0)
    assert t.strain(10.0, 10e3).inside
    with pytest.raises(RangeError, match=r"covers force \[-5, 17"):
        t.strain(-6.0, 10e3)
    assert t.strain(30.0, 30e3, clamp=True).value == pytest.approx(t.strain(20.0, 30e3).value)
    with pytest.raises(RangeError, match="no bending tables"):
        t.phi(0.01, 0.04)


# ------------------------------------------------------------------ monotonicity
def test_high_pressure_fold_is_detected_and_the_rest_branch_kept(act):
    with pytest.warns(MonotonicityWarning, match=r"not decreasing in strain .*pressure\(s\) 80000"):
        t = build_lut(PAPER, LUTGrid(pressure_max_Pa=120e3, pressure_step_Pa=5e3, n_strain=65, bending=False),
                      progress=False, selfcheck=0)
    assert t.strain_range[0] == pytest.approx(-0.99) and t.pressure_range[1] < 80e3
    assert any("rest state" in n for n in t.meta["notes"])
    with pytest.raises(RangeError):  # never a silently wrong branch: refused beyond the kept region
        t.strain(20.0, 100e3)
    st = act.axial(0.3, 50e3)
    assert t.strain(float(st.force), 50e3).value == pytest.approx(0.3, abs=1e-5)


def test_vacuum_snap_through_is_detected(act):
    with pytest.warns(MonotonicityWarning, match="not decreasing in strain"):
        t = build_lut(PAPER, LUTGrid(pressure_min_Pa=-60e3, pressure_max_Pa=0.0, pressure_step_Pa=5e3,
                                     n_strain=65, bending=False), progress=False, selfcheck=0)
    lo, hi = t.strain_range
    assert lo <= 0.0 <= hi and t.pressure_range[1] == 0.0
    e = np.linspace(lo, hi, 7)
    p = np.full(7, t.pressure_range[0])
    F = act.force(e, p)
    assert np.allclose(t.strain(F, p).value, e, atol=1e-4)


def test_branch_selection_prefers_the_rest_state():
    ok = np.ones((10, 4), bool)
    ok[6:, 3] = False  # a fold at high strain and the highest pressure
    assert lutbuild._best_rectangle(ok, (2.0, 0.0)) == (0, 10, 0, 3)
    ok = np.ones((10, 4), bool)
    ok[:3, :] = False  # non-monotone below the rest state at every pressure
    assert lutbuild._best_rectangle(ok, (5.0, 0.0)) == (3, 10, 0, 4)


# ------------------------------------------------------------------ prescribed inner nodes
def test_prescribed_mode_uses_the_affine_closed_form():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = build_lut(PAPER, LUTGrid(n_strain=65, pressure_step_Pa=10e3, bending=False), inner="prescribed",
                      progress=False)
    assert "pressure_inverse" not in t._t and t.meta["inner"] == "prescribed"
    assert t.strain_range[1] == pytest.approx(lutmod.PRESCRIBED_STRAIN_MAX)
    ap = Actuator(PAPER, inner="prescribed")
    e = np.linspace(-0.9, 1.7, 9)
    p = np.linspace(0, 40e3, 9)
    F = ap.force(e, p)
    assert np.max(np.abs(t.pressure(F, e).value - p)) < 2.0
    assert np.max(np.abs(t.strain(F, p).value - e)) < 1e-4
    assert t.pressure(float(F[3]), float(e[3])).value == pytest.approx(p[3], abs=2.0)


# ------------------------------------------------------------------ file format
def test_save_load_round_trip_and_metadata(small, small_file):
    t = ActuatorLUT.load(small_file, PAPER)
    m = t.meta
    assert m["design_digest"] == PAPER.digest and m["design"] == PAPER.model_dump()
    assert m["model_version"] == ocm.MODEL_VERSION and m["ocm_version"] == ocm.__version__
    assert m["model"] == "layer" and m["inner"] == "relaxed" and m["format"] == lutmod.FORMAT
    assert m["built_utc"].endswith("+00:00") and len(m["checksum_sha256"]) == 64
    assert m["grid"]["n_strain"] == 33 and m["units"]["axial_force"]["value"] == "force_N"
    assert t.design == PAPER
    for f in (lambda x: x.strain(10.0, 12e3), lambda x: x.pressure(5.0, 0.3), lambda x: x.force(0.2, 3e3),
              lambda x: x.phi(0.01, 0.045, 7e3), lambda x: x.moment(0.4, 0.045, 7e3)):
        assert f(t) == f(small)
    assert ActuatorLUT.load(small_file).design == PAPER  # no design given: accepted, design from the file


def test_load_refuses_another_design(small_file):
    other = PAPER.replace(k_b_N_per_m=1400.0, name="stiffer")
    with pytest.raises(DataError, match=r"built for design 'paper'.*'stiffer'.*k_b_N_per_m: LUT 1300.0 vs requested "
                                        r"1400.0.*ocm lut build --design"):
        ActuatorLUT.load(small_file, other)


def test_load_refuses_another_model_version(small_file, monkeypatch):
    monkeypatch.setattr(ocm, "MODEL_VERSION", "999")
    with pytest.raises(DataError, match=r"model version '1'.*model version '999'.*ocm lut build"):
        ActuatorLUT.load(small_file)


def test_truncated_corrupt_and_foreign_files_are_refused(small_file, tmp_path):
    data = small_file.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(data[: len(data) // 2])
    bad = bytearray(data)
    bad[len(data) // 2] ^= 0xFF
    (tmp_path / "corrupt.npz").write_bytes(bytes(bad))
    (tmp_path / "text.npz").write_text("not a table")
    np.savez(tmp_path / "foreign.npz", a=np.zeros(3))
    np.savez(tmp_path / "objects.npz", a=np.array([{"x": 1}], dtype=object))
    for name, msg in (("trunc", "truncated or corrupt"), ("corrupt", "truncated or corrupt|checksum"),
                      ("text", "not a .npz file"), ("foreign", "not an ocm LUT"), ("missing", "not found"),
                      ("objects", "arrays of Python objects")):
        with pytest.raises(DataError, match=msg) as err:
            ActuatorLUT.load(tmp_path / f"{name}.npz")
        assert "pickle=" not in str(err.value)  # numpy's Python argument, not the user's words


def test_modified_arrays_fail_the_checksum(small_file, tmp_path):
    with np.load(small_file) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["axial_force__d00"] = arrays["axial_force__d00"] + 1e-9
    np.savez(tmp_path / "edited.npz", **arrays)
    with pytest.raises(DataError, match="checksum mismatch"):
        ActuatorLUT.load(tmp_path / "edited.npz")


def test_edited_metadata_is_refused(small_file, tmp_path):
    """The checksum covers the metadata: editing a note, the grid or the design record (and
    keeping the arrays) is refused with a message saying the metadata was edited."""
    with np.load(small_file) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("__meta__")))
    for key, value in (("notes", ["nothing was cut"]), ("force_limits_N", [-1.0, 1.0]),
                       ("design", {**meta["design"], "strain_max": 0.9})):
        edited = {**meta, key: value}
        np.savez(tmp_path / "edited.npz", __meta__=np.array(json.dumps(edited, sort_keys=True)), **arrays)
        with pytest.raises(DataError, match=r"metadata checksum mismatch: the metadata .* was edited"):
            ActuatorLUT.load(tmp_path / "edited.npz")
    # the untouched record re-serialised is accepted (the checksum is over canonical JSON)
    np.savez(tmp_path / "same.npz", __meta__=np.array(json.dumps(meta, indent=1)), **arrays)
    assert ActuatorLUT.load(tmp_path / "same.npz").strain(10.0, 1e4) == ActuatorLUT.load(small_file).strain(10.0, 1e4)


def test_an_older_format_is_refused_with_the_rebuild_command(small_file, tmp_path):
    with np.load(small_file) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("__meta__")))
    meta["format"] = "ocm-lut/1"
    np.savez(tmp_path / "old.npz", __meta__=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(DataError, match=r"format 'ocm-lut/1', this ocm reads 'ocm-lut/2'.*ocm lut build"):
        ActuatorLUT.load(tmp_path / "old.npz")


def test_queries_flag_strains_outside_the_operating_range(small):
    lo, hi = PAPER.strain_min, PAPER.strain_max
    assert small.operating_strain_range == (lo, hi) and small.strain_range[1] > hi
    tol = OPERATING_TOL  # a strain this close to a limit counts as inside (the tables' rounding)
    e = np.array([lo - 0.1, lo - 2 * tol, lo - 0.5 * tol, lo, 0.0, hi, hi + 0.5 * tol, hi + 2 * tol, hi + 0.1, 1.5])
    want = (e >= lo - tol) & (e <= hi + tol)
    assert want.tolist() == [False, False, True, True, True, True, True, False, False, False]
    F = small.force(e, 1e4)
    assert np.array_equal(F.in_operating_range, want) and F.inside.all()
    back = small.strain(F.value, 1e4)  # the flag of a strain query is on its result
    assert np.array_equal(back.in_operating_range, (back.value >= lo - tol) & (back.value <= hi + tol))
    assert back.in_operating_range[4] and not back.in_operating_range[9]
    assert np.array_equal(small.pressure(F.value, e).in_operating_range, want)
    assert np.array_equal(small.dstrain(F.value, 1e4).in_operating_range, back.in_operating_range)
    s = PAPER.l0_m * (1 + e)  # bending queries: the initial strain s/l0 - 1
    e0 = s / PAPER.l0_m - 1
    assert np.array_equal(small.moment(0.05, s, 0.0).in_operating_range, (e0 >= lo - tol) & (e0 <= hi + tol))
    q = small.strain(float(F.value[9]), 1e4)  # scalars: Python bools, and float(q) is the value
    assert q.in_operating_range is False and q.inside is True and float(q) == q.value
    assert small.force(0.1, 1e4).in_operating_range is True
    d = small.dstrain(10.0, 1e4)
    assert isinstance(d.value, tuple) and len(d.value) == 2 and d.inside is True


def test_cli_query_warns_outside_the_operating_range(small_file):
    r = CliRunner().invoke(cli, ["lut", "query", str(small_file), "--strain", "1.2", "--pressure", "10kPa", "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["in_operating_range"] is False and out["inside"] is True
    assert "strain 1.2 is outside the design's operating range [-0.6, 0.6]" in r.stderr
    r = CliRunner().invoke(cli, ["lut", "query", str(small_file), "--strain", "0.3", "--pressure", "10kPa"])
    assert r.exit_code == 0 and "operating range" not in r.stderr


_TWO = """
import sys, time
import ocm.lut.build as b
calls = []
real = b.build_lut
def slow(*a, **k):
    calls.append(1)
    time.sleep(1.0)  # both processes are inside cached_lut at the same time
    return real(*a, **k)
b.build_lut = slow
from ocm.design import PAPER
from ocm.lut import LUTGrid, cached_lut
grid = LUTGrid(n_strain=9, pressure_step_Pa=20e3, n_force=9, bending=False)
lut = cached_lut(PAPER, grid, progress=False, selfcheck=0, quiet=True)
print(len(calls), lut.meta["built_utc"], lut.strain(5.0, 1e4).value)
"""


def test_two_processes_build_the_cached_table_once(tmp_path):
    import subprocess

    env = {**__import__("os").environ, "OCM_CACHE": str(tmp_path)}
    procs = [subprocess.Popen([sys.executable, "-c", _TWO], env=env, stdout=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=300)[0].split() for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert sorted(int(o[0]) for o in outs) == [0, 1]  # one built it, the other loaded its file
    assert outs[0][1:] == outs[1][1:]
    files = sorted(f.name for f in tmp_path.iterdir())  # the table, its lock, its pack cache
    assert len(files) == 3 and files[0].endswith(".npz") and files[1].endswith(".npz.lock") \
        and files[2].endswith(".npz.pack")  # no temporary left
    assert sorted(f.name.split("-")[-1] for f in (tmp_path / files[2]).iterdir()) == ["blob.npy", "row.npy"]


def test_default_lut_is_memoised_and_cached_on_disk(lut, tmp_path, monkeypatch):
    assert default_lut(PAPER) is lut  # memoised in the process
    files = list((tmp_path / "c").glob("*")) if (tmp_path / "c").exists() else []
    assert files == []
    # a cache entry that fails validation is rebuilt (small grid to stay fast)
    monkeypatch.setenv("OCM_CACHE", str(tmp_path / "c"))
    monkeypatch.setattr(lutgrid, "LUTGrid", lambda: SMALL)  # (default_lut reads it on each call)
    lutcache._MEMO.clear()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", lutmod.AccuracyWarning)
            a = default_lut(PAPER, progress=False)
        (path,) = list((tmp_path / "c").glob("lut-*.npz"))
        assert PAPER.digest[:16] in path.name and f"-m{ocm.MODEL_VERSION}-" in path.name
        lutcache._MEMO.clear()
        b = default_lut(PAPER, progress=False)  # from disk
        assert b.meta["built_utc"] == a.meta["built_utc"]
        path.write_bytes(path.read_bytes()[:100])
        lutcache._MEMO.clear()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            c = default_lut(PAPER, progress=False)
        assert any("rejected" in str(w.message) for w in caught)
        assert c.strain(10.0, 1e4).value == pytest.approx(a.strain(10.0, 1e4).value)
    finally:
        lutcache._MEMO.clear()


# ------------------------------------------------------------------ other models
def test_stack_model_is_wired_and_recorded():
    from ocm.stack import stack_axial_force

    t = build_lut(PAPER, LUTGrid(strain_min=-0.5, strain_max=0.5, n_strain=9, pressure_step_Pa=20e3, n_force=17,
                                 bending=False), model="stack", progress=False)
    assert t.meta["model"] == "stack"
    e = np.array([-0.3, 0.2])
    F = stack_axial_force(PAPER, e, [20e3])[0]
    assert np.allclose(t.strain(F, 20e3).value, e, atol=2e-3)


def test_bad_grid_and_options():
    with pytest.raises(DesignError, match="exceeds eps"):
        build_lut(PAPER, LUTGrid(strain_max=3.0), progress=False)
    with pytest.raises(DesignError, match="model"):
        build_lut(PAPER, model="finite-elements", progress=False)
    with pytest.raises(Exception, match="pressure_max_Pa"):
        LUTGrid(pressure_min_Pa=10.0, pressure_max_Pa=5.0)


# ------------------------------------------------------------------ CLI
def test_cli_build_info_query(tmp_path):
    out = tmp_path / "t.lut.npz"
    r = CliRunner().invoke(cli, ["lut", "build", "--out", str(out), "--quiet", "--n-strain", "33",
                                 "--pressure-step", "10kPa", "--n-force", "33", "--no-bending"])
    assert r.exit_code == 0, r.output
    assert "wrote" in r.output and out.exists()
    r = CliRunner().invoke(cli, ["lut", "info", str(out)])
    assert r.exit_code == 0 and "design 'paper'" in r.output and "model version 1" in r.output
    meta = json.loads(CliRunner().invoke(cli, ["lut", "info", str(out), "--json"]).output)
    assert meta["design_digest"] == PAPER.digest
    r = CliRunner().invoke(cli, ["lut", "query", str(out), "--force", "10", "--pressure", "10kPa", "--json"])
    got = json.loads(r.output)
    assert got["inside"] and got["strain"] == pytest.approx(ActuatorLUT.load(out).strain(10.0, 1e4).value)
    r = CliRunner().invoke(cli, ["lut", "query", str(out), "--force", "10", "--strain", "0.1"])
    assert r.exit_code == 0 and r.output.startswith("pressure = ")
    r = CliRunner().invoke(cli, ["lut", "query", str(out), "--force", "100", "--pressure", "10kPa"])
    assert isinstance(r.exception, RangeError) and "outside the table" in str(r.exception)
    r = CliRunner().invoke(cli, ["lut", "query", str(out), "--force", "100", "--pressure", "10kPa", "--clamp"])
    assert r.exit_code == 0 and "clamped" in r.output
    r = CliRunner().invoke(cli, ["lut", "query", str(out), "--force", "1", "--pressure", "10N"])
    assert r.exit_code == 2 and "not a unit of pressure" in r.output
    r = CliRunner().invoke(cli, ["lut", "query", str(out), "--force", "1"])
    assert r.exit_code == 2 and "give one of" in r.output
    r = CliRunner().invoke(cli, ["lut", "query", str(out), "--moment", "0.01", "--length", "40mm"])
    assert isinstance(r.exception, RangeError) and "no bending tables" in str(r.exception)


def test_cli_bending_query_and_bad_files(small_file, tmp_path):
    r = CliRunner().invoke(cli, ["lut", "query", str(small_file), "--moment", "20Nmm", "--length", "40mm", "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["phi_rad"] == pytest.approx(ActuatorLUT.load(small_file).phi(0.02, 0.04).value)
    r = CliRunner().invoke(cli, ["lut", "query", str(small_file), "--phi", "30deg", "--length", "0.04"])
    assert r.exit_code == 0 and r.output.startswith("moment = ")
    design = tmp_path / "d.toml"
    design.write_text(ocm.design.design_to_toml(PAPER.replace(k_h_N=0.2)))
    r = CliRunner().invoke(cli, ["lut", "query", str(small_file), "--force", "1", "--pressure", "0",
                                 "--design", str(design)])
    assert isinstance(r.exception, DataError) and "k_h_N: LUT 0.1 vs requested 0.2" in str(r.exception)
    (tmp_path / "bad.npz").write_bytes(small_file.read_bytes()[:1000])
    r = CliRunner().invoke(cli, ["lut", "info", str(tmp_path / "bad.npz")])
    assert isinstance(r.exception, DataError) and "truncated or corrupt" in str(r.exception)
