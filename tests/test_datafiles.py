"""Reading measured CSV tables: good files and every error case, with message content."""

import numpy as np
import pytest

from ocm.datafiles import read_table
from ocm.errors import DataError

FORCE = {"strain": "OCM strain", "pressure_Pa": "chamber pressure", "force_N": "axial force"}


def _write(tmp_path, text, name="data.csv"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_good_file_round_trip(tmp_path):
    strain = np.linspace(-0.6, 0.6, 7)
    pressure = np.full(7, 15e3)
    force = 2.5 * strain - 0.1
    lines = ["# force-strain sweep, 15 kPa", "strain,pressure_Pa,force_N,comment"]
    lines += [f"{float(s)!r},{float(p)!r},{float(f)!r},ok" for s, p, f in zip(strain, pressure, force)]
    path = _write(tmp_path, "\n".join(lines) + "\n\n")
    t = read_table(path, FORCE, {"moment_Nm": "bending moment"})
    assert set(t) == {"strain", "pressure_Pa", "force_N"}  # absent optional column not returned
    np.testing.assert_array_equal(t["strain"], strain)  # repr() round-trips exactly
    np.testing.assert_array_equal(t["pressure_Pa"], pressure)
    np.testing.assert_array_equal(t["force_N"], force)
    assert t["force_N"].dtype == float


def test_optional_column_and_direction(tmp_path):
    path = _write(
        tmp_path,
        "strain, force_N ,Direction,moment_Nm\n"
        "0.0,0.0,loading,0.01\n"
        "0.1,0.5, LOADING ,0.02\n"
        "0.1,0.4,Unloading,0.03\n"
        "0.0,0.05,unloading,0.04\n",
    )
    t = read_table(path, {"strain": "", "force_N": ""}, {"moment_Nm": "bending moment"})
    np.testing.assert_array_equal(t["loading"], [True, True, False, False])
    np.testing.assert_allclose(t["moment_Nm"], [0.01, 0.02, 0.03, 0.04])
    assert t["loading"].dtype == bool


def test_unknown_direction_names_line(tmp_path):
    path = _write(tmp_path, "strain,force_N,direction\n0,0,loading\n0.1,0.2,up\n")
    with pytest.raises(DataError) as e:
        read_table(path, {"strain": "", "force_N": ""})
    msg = str(e.value)
    assert "data.csv, line 3" in msg and "'direction'" in msg and "'up'" in msg
    assert "'loading' or 'unloading'" in msg


def test_direction_required(tmp_path):
    path = _write(tmp_path, "strain,force_N\n0,0\n")
    with pytest.raises(DataError, match="missing required column 'direction'"):
        read_table(path, {"strain": "", "force_N": ""}, require_direction=True)


def test_missing_columns_lists_missing_and_found(tmp_path):
    path = _write(tmp_path, "strain,time_s\n0,0\n")
    with pytest.raises(DataError) as e:
        read_table(path, FORCE)
    msg = str(e.value)
    assert "data.csv, line 1" in msg
    assert "'pressure_Pa' (chamber pressure)" in msg and "'force_N' (axial force)" in msg
    assert "Found columns: strain, time_s" in msg
    assert "'strain' (" not in msg  # present, so not listed as missing


def test_wrong_unit_pressure_kpa(tmp_path):
    path = _write(tmp_path, "strain,pressure_kPa,force_N\n0,15,0.1\n")
    with pytest.raises(DataError) as e:
        read_table(path, FORCE)
    msg = str(e.value)
    assert "line 1" in msg and "'pressure_kPa'" in msg and "unit 'kPa'" in msg
    assert "expected in Pa" in msg
    assert "multiply the values by 1000 (1 kPa = 1000 Pa)" in msg
    assert "rename the column to 'pressure_Pa'" in msg


def test_wrong_unit_force_mn_and_moment(tmp_path):
    path = _write(tmp_path, "strain,pressure_Pa,force_mN,moment_N_mm\n0,0,100,5\n")
    with pytest.raises(DataError) as e:
        read_table(path, FORCE, {"moment_Nm": "bending moment"})
    msg = str(e.value)
    assert "'force_mN'" in msg and "multiply the values by 0.001 (1 mN = 0.001 N)" in msg
    # an optional column present only in a wrong unit is refused too
    assert "'moment_N_mm'" in msg and "(1 N_mm = 0.001 Nm)" in msg


def test_wrong_dimension_and_missing_suffix(tmp_path):
    path = _write(tmp_path, "strain,pressure_N,force\n0,0,1\n")
    with pytest.raises(DataError) as e:
        read_table(path, FORCE)
    msg = str(e.value)
    assert "'pressure_N'" in msg and "not a unit of Pa" in msg
    assert "column 'force' has no unit suffix" in msg and "'force_N'" in msg


def test_strain_in_percent_and_degrees(tmp_path):
    path = _write(tmp_path, "strain_pct,phi_deg\n10,5\n")
    with pytest.raises(DataError) as e:
        read_table(path, {"strain": "OCM strain", "phi_rad": "bending angle"})
    msg = str(e.value)
    assert "'strain_pct'" in msg and "plain fraction" in msg and "0.01" in msg
    assert "'phi_deg'" in msg and "0.01745329252" in msg


def test_case_only_difference(tmp_path):
    path = _write(tmp_path, "Force_N\n1\n")
    with pytest.raises(DataError, match="only in letter case"):
        read_table(path, {"force_N": ""})


def test_non_numeric_cell(tmp_path):
    path = _write(tmp_path, "strain,pressure_Pa,force_N\n0,0,0.1\n0.1,abc,0.2\n0.2,0,\"1,5\"\n")
    with pytest.raises(DataError) as e:
        read_table(path, FORCE)
    msg = str(e.value)
    assert "data.csv" in msg
    assert "line 3, column 'pressure_Pa': 'abc' is not a number" in msg
    assert "line 4, column 'force_N': '1,5' is not a number (decimal comma?" in msg


def test_nan_and_empty_rows_name_lines_at_most_five(tmp_path):
    rows = ["strain,force_N"]
    for i in range(10):
        rows.append(f"{i / 10},{'nan' if i % 2 else '1.0'}")  # NaN on lines 3, 5, 7, 9, 11
    rows.append(",")  # an empty row, line 12
    rows.append("0.5,inf")  # line 13
    path = _write(tmp_path, "\n".join(rows) + "\n")
    with pytest.raises(DataError) as e:
        read_table(path, {"strain": "", "force_N": ""})
    msg = str(e.value)
    assert "7 row(s) with empty or NaN/inf values at line(s) 3, 5, 7, 9, 11 and 2 more" in msg
    assert "line 3 column 'force_N'" in msg
    assert "12" not in msg.split("at line(s)")[1].split("(")[0]  # only five line numbers shown


def test_single_empty_cell(tmp_path):
    path = _write(tmp_path, "voltage_V,length_m\n1.0,0.064\n2.0,\n")
    with pytest.raises(DataError, match=r"line\(s\) 3 \(line 3 column 'length_m'\)"):
        read_table(path, {"voltage_V": "", "length_m": ""})


def test_empty_file_and_header_only(tmp_path):
    with pytest.raises(DataError, match="empty.csv: the file is empty"):
        read_table(_write(tmp_path, "", "empty.csv"), FORCE)
    with pytest.raises(DataError, match="blank.csv: the file is empty"):
        read_table(_write(tmp_path, "\n  \n# only a comment\n", "blank.csv"), FORCE)
    with pytest.raises(DataError, match=r"header \(line 1\) but no data rows"):
        read_table(_write(tmp_path, "strain,pressure_Pa,force_N\n", "hdr.csv"), FORCE)


def test_missing_file(tmp_path):
    with pytest.raises(DataError, match="nope.csv: file not found"):
        read_table(tmp_path / "nope.csv", FORCE)


def test_ragged_row_and_duplicate_column(tmp_path):
    path = _write(tmp_path, "strain,force_N\n0,1\n0.1,2,3\n")
    with pytest.raises(DataError, match="line 3: 3 cell"):
        read_table(path, {"strain": "", "force_N": ""})
    path = _write(tmp_path, "strain,force_N,strain\n0,1,0\n", "dup.csv")
    with pytest.raises(DataError, match="'strain' appears twice"):
        read_table(path, {"strain": "", "force_N": ""})


def test_semicolon_hint(tmp_path):
    path = _write(tmp_path, "strain;force_N\n0;1\n")
    with pytest.raises(DataError, match="';' or tabs"):
        read_table(path, {"strain": "", "force_N": ""})
