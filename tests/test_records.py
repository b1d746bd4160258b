"""The test-record schema: units, defaults, and every class of bad input."""

import json
import math
import re
import subprocess
import sys
from importlib import resources
from pathlib import Path

import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bayes_sideswipe.errors import RecordError
from bayes_sideswipe.records import SCHEMA_VERSION, read_test_records, schema, validate_records
from bayes_sideswipe.units import FT

DEG = math.pi / 180
MPH = 0.44704
LB = 0.45359237
DOCS = Path(__file__).resolve().parents[1] / "docs" / "test-records.md"

GOOD = """\
test_id,configuration,vehicle,model_year,overlap [%],mass [lb],v0 [mph],heading [deg],vx_post [mph],vy_post [km/h],omega_post [deg/s],phi [deg],mu_frac [%],e,sigma_vx [ft/s]
T-1,barrier,Ford Fusion,2008,25,3569,40.0,-5,13.7,-11.7,102.8,29,85.2,0.1,1.5
"""


def write(tmp_path, text, name="tests.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def problems_of(tmp_path, text, name="bad_records.csv"):
    path = write(tmp_path, text, name)
    with pytest.raises(RecordError) as info:
        read_test_records(path)
    message = str(info.value)
    assert name in message  # every message names the file
    return message


# --------------------------------------------------------------------------
# good input


def test_units_in_headers_convert_to_si(tmp_path):
    df = read_test_records(write(tmp_path, GOOD))
    r = df.iloc[0]
    assert r.v0 == pytest.approx(40.0 * MPH)
    assert r.mass == pytest.approx(3569 * LB)
    assert r.overlap == pytest.approx(0.25)
    assert r.heading == pytest.approx(-5 * DEG)
    assert r.vx_post == pytest.approx(13.7 * MPH)
    assert r.vy_post == pytest.approx(-11.7 / 3.6)
    assert r.omega_post == pytest.approx(102.8 * DEG)
    assert r.phi == pytest.approx(29 * DEG)
    assert r.mu_frac == pytest.approx(0.852)
    assert r.e == pytest.approx(0.1)
    assert r.sigma_vx == pytest.approx(1.5 * FT)
    assert r.model_year == 2008 and r.vehicle == "Ford Fusion"


def test_defaults_and_canonical_columns(tmp_path):
    df = read_test_records(write(tmp_path, GOOD))
    r = df.iloc[0]
    assert (r.vehicle_label, r.outlier, r.vy0, r.omega0) == ("a", False, 0.0, 0.0)
    assert list(df.columns) == list(schema()["properties"])  # canonical names, schema order, no units
    assert math.isnan(r.yaw_inertia)  # optional, absent
    assert df.attrs["schema_version"] == SCHEMA_VERSION == "1.1"  # 1.1 only added optional columns
    assert df.attrs["source"].endswith("tests.csv")


def test_header_without_unit_is_si(tmp_path):
    text = "test_id,configuration,v0,vx_post,vy_post,omega_post,phi\nT,barrier,17.86,6.13,-3.26,1.79,0.5\n"
    r = read_test_records(write(tmp_path, text)).iloc[0]
    assert (r.v0, r.vx_post, r.vy_post, r.omega_post, r.phi) == (17.86, 6.13, -3.26, 1.79, 0.5)


def test_reported_changes_fill_post_velocities(tmp_path):
    # Appendix 2, Part 1, row CF11002: v0 58.60, dVx 38.49, dVy 10.69 ft/s, Omega 102.75 deg/s
    text = "test_id,configuration,v0 [ft/s],dvx_reported [ft/s],dvy_reported [ft/s],omega [deg/s]\nCF11002,barrier,58.60,38.49,10.69,102.75\n"
    r = read_test_records(write(tmp_path, text)).iloc[0]
    assert r.vx_post == pytest.approx(20.11 * FT)
    assert r.vy_post == pytest.approx(-10.69 * FT)
    assert r.omega_post == pytest.approx(102.75 * DEG)


def test_magnitude_only_rows_are_complete_but_fill_nothing(tmp_path):
    text = "test_id,vehicle_label,configuration,v0 [ft/s],dv_reported [ft/s],omega [deg/s]\nV,a,vehicle,58.51,31.1,67.33\nV,b,vehicle,58.60,32.3,85.33\n"
    df = read_test_records(write(tmp_path, text))
    assert list(df.vehicle_label) == ["a", "b"]
    assert df.vx_post.isna().all()


def test_validate_records_takes_a_dataframe_and_is_idempotent(tmp_path):
    frame = pd.DataFrame({"test_id": ["X"], "configuration": ["barrier"], "v0 [mph]": [40.0],
                          "vx_post": [6.0], "vy_post": [-3.0], "omega_post": [1.8], "outlier": [True]})
    df = validate_records(frame, source="my frame")
    assert df.v0.iloc[0] == pytest.approx(40 * MPH) and bool(df.outlier.iloc[0])
    again = validate_records(df, source="again")
    pd.testing.assert_frame_equal(df, again)
    assert list(frame.columns)[2] == "v0 [mph]" and frame["v0 [mph]"].iloc[0] == 40.0  # input untouched


def test_angle_bounds_are_inclusive(tmp_path):
    text = "test_id,configuration,v0,vx_post,vy_post,omega_post,heading [deg]\nA,barrier,10,5,0,0,180\nB,barrier,10,5,0,0,-180\n"
    df = read_test_records(write(tmp_path, text))
    assert df.heading.tolist() == pytest.approx([math.pi, -math.pi])


@settings(max_examples=30, deadline=None)
@given(speed=st.floats(0.1, 200.0), angle=st.floats(-180.0, 180.0))
def test_unit_conversion_property(speed, angle):
    frame = pd.DataFrame({"test_id": ["P"], "configuration": ["barrier"], "v0 [mph]": [repr(speed)],
                          "vx_post [km/h]": [repr(speed)], "vy_post": ["0"], "omega_post": ["0"], "phi [deg]": [repr(angle)]})
    r = validate_records(frame, source="hypothesis").iloc[0]
    assert r.v0 == pytest.approx(speed * MPH, rel=1e-12)
    assert r.vx_post == pytest.approx(speed / 3.6, rel=1e-12)
    assert r.phi == pytest.approx(math.radians(angle), rel=1e-12, abs=1e-15)


def test_reading_writes_nothing(tmp_path):
    path = write(tmp_path, GOOD)
    before = sorted(p.name for p in tmp_path.iterdir()), path.read_bytes(), path.stat().st_mtime_ns
    read_test_records(path)
    with pytest.raises(RecordError):
        read_test_records(write(tmp_path, "test_id,nope\nx,1\n", "bad.csv"))
    after = sorted(p.name for p in tmp_path.iterdir()), path.read_bytes(), path.stat().st_mtime_ns
    assert after[0] == sorted(before[0] + ["bad.csv"]) and after[1:] == before[1:]


def test_records_and_database_do_not_import_jax():
    code = "import sys, bayes_sideswipe.records, bayes_sideswipe.database; sys.exit('jax' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


# --------------------------------------------------------------------------
# bad input: each class names the file, the row and the column

HEAD = "test_id,configuration,v0 [mph],vx_post,vy_post,omega_post"


@pytest.mark.parametrize(
    ("text", "row", "column", "expected"),
    [
        pytest.param(HEAD + ",vo [mph]\nT1,barrier,40,6,-3,1.8,40\n", "header", "'vo [mph]'", "did you mean 'v0'", id="unknown-column"),
        pytest.param(HEAD.replace("v0 [mph]", "v0 [kg]") + "\nT1,barrier,40,6,-3,1.8\n", "header", "'v0 [kg]'", "not a speed unit", id="wrong-unit-dimension"),
        pytest.param(HEAD + ",e [deg]\nT1,barrier,40,6,-3,1.8,0.1\n", "header", "'e [deg]'", "not a dimensionless unit", id="angle-unit-on-fraction"),
        pytest.param(HEAD + ",test_id\nT1,barrier,40,6,-3,1.8,T2\n", "header", "'test_id'", "appears twice", id="duplicate-column"),
        pytest.param(HEAD + ",vehicle [ft]\nT1,barrier,40,6,-3,1.8,Fusion\n", "header", "'vehicle [ft]'", "takes no unit", id="unit-on-text"),
        pytest.param("test_id,configuration,vx_post,vy_post,omega_post\nT1,barrier,6,-3,1.8\n", "header", "'v0'", "required column 'v0' is missing", id="missing-required-column"),
        pytest.param(HEAD + "\nT1,barrier,40,6,-3,1.8\nT2,barrier,,6,-3,1.8\n", "data row 2 (test_id 'T2')", "'v0 [mph]'", "missing value", id="missing-required-value"),
        pytest.param(HEAD + "\n,barrier,40,6,-3,1.8\n", "data row 1", "'test_id'", "missing value", id="missing-test-id"),
        pytest.param(HEAD + "\nT1,barrier,fast,6,-3,1.8\n", "data row 1 (test_id 'T1')", "'v0 [mph]'", "expected a finite number", id="bad-type-number"),
        pytest.param(HEAD + ",model_year\nT1,barrier,40,6,-3,1.8,2012.5\n", "data row 1 (test_id 'T1')", "'model_year'", "expected an integer", id="bad-type-integer"),
        pytest.param(HEAD + ",outlier\nT1,barrier,40,6,-3,1.8,maybe\n", "data row 1 (test_id 'T1')", "'outlier'", "expected true or false", id="bad-type-boolean"),
        pytest.param(HEAD + "\nT1,sled,40,6,-3,1.8\n", "data row 1 (test_id 'T1')", "'configuration'", "expected one of 'barrier', 'vehicle'", id="bad-enum"),
        pytest.param(HEAD + ",e\nT1,barrier,40,6,-3,1.8,1.5\n", "data row 1 (test_id 'T1')", "'e'", "expected 0 <= e <= 1", id="range-e"),
        pytest.param(HEAD + ",mu_frac\nT1,barrier,40,6,-3,1.8,85.2\n", "data row 1 (test_id 'T1')", "'mu_frac'", "'mu_frac [%]'", id="range-percent-hint"),
        pytest.param(HEAD + ",mass [lb]\nT1,barrier,40,6,-3,1.8,-3000\n", "data row 1 (test_id 'T1')", "'mass [lb]'", "expected mass > 0 kg", id="range-mass"),
        pytest.param(HEAD + ",overlap [%]\nT1,barrier,40,6,-3,1.8,100\n", "data row 1 (test_id 'T1')", "'overlap [%]'", "expected 0 < overlap < 1", id="range-overlap"),
        pytest.param(HEAD + ",heading [deg]\nT1,barrier,40,6,-3,1.8,200\n", "data row 1 (test_id 'T1')", "'heading [deg]'", "-180 <= heading <= 180 deg", id="range-heading"),
        pytest.param(HEAD + ",sigma_vx\nT1,barrier,40,6,-3,1.8,0\n", "data row 1 (test_id 'T1')", "'sigma_vx'", "sigma_vx > 0", id="range-sigma"),
        pytest.param(HEAD + "\nT1,barrier,-40,6,-3,1.8\n", "data row 1 (test_id 'T1')", "'v0 [mph]'", "v0 > 0", id="range-v0"),
        pytest.param(HEAD + "\nT1,barrier,40,6,-3,1.8\nT2,barrier,40,6,-3,1.8\nT1,barrier,41,6,-3,1.8\n", "data rows 1 and 3 (test_id 'T1')", "'vehicle_label'", "duplicate (test_id, vehicle_label)", id="duplicate-id"),
        pytest.param("test_id,configuration,v0,vx_post,omega\nT1,barrier,17,6,1.8\n", "data row 1 (test_id 'T1')", "post-impact measurements", "no complete set", id="no-measurement-set"),
        pytest.param(HEAD + "\nT1,barrier,40,6,-3\n", "data row 1", "", "has 5 fields; expected 6", id="ragged-row"),
    ],
)
def test_bad_input_names_file_row_and_column(tmp_path, text, row, column, expected):
    message = problems_of(tmp_path, text)
    line = next((ln for ln in message.splitlines() if expected in ln), None)
    assert line is not None, message
    assert row in line and column in line, line
    assert "bad_records.csv" in line


def test_all_problems_are_reported_together(tmp_path):
    text = HEAD + ",e,bogus\nT1,barrier,fast,6,-3,1.8,2,x\nT1,barrier,40,6,-3,1.8,0.1,y\nT3,boat,40,6,-3,1.8,0.1,z\n"
    path = write(tmp_path, text, "many.csv")
    with pytest.raises(RecordError) as info:
        read_test_records(path)
    stages = [stage for stage, _, _ in info.value.problems]
    wheres = " | ".join(where for _, where, _ in info.value.problems)
    assert len(info.value.problems) == 5, str(info.value)  # bogus, fast, boat; e = 2, duplicate T1
    assert stages == sorted(stages, key=["schema", "meaning"].index)  # schema first, then meaning
    for piece in ("'bogus'", "data row 1", "data row 3 (test_id 'T3')", "data rows 1 and 2"):
        assert piece in wheres
    assert str(info.value).startswith(f"{path}: 5 problems")


def test_missing_file_and_empty_file(tmp_path):
    with pytest.raises(RecordError, match="nope.csv"):
        read_test_records(tmp_path / "nope.csv")
    with pytest.raises(RecordError, match="empty.csv: empty file"):
        read_test_records(write(tmp_path, "\n", "empty.csv"))


def test_validate_records_names_its_source():
    frame = pd.DataFrame({"test_id": ["X"], "configuration": ["barrier"], "v0": [-1.0], "vx_post": [1.0], "vy_post": [0.0], "omega_post": [0.0]})
    with pytest.raises(RecordError, match=r"my frame, data row 1 \(test_id 'X'\), column 'v0'"):
        validate_records(frame, source="my frame")


def test_record_error_is_the_package_exception():
    from bayes_sideswipe.errors import BayesSideswipeError

    assert issubclass(RecordError, BayesSideswipeError) and issubclass(RecordError, ValueError)


# --------------------------------------------------------------------------
# the schema file and its documentation


def test_schema_file_is_valid_json_schema_with_si_default_units():
    from jsonschema import Draft202012Validator

    text = (resources.files("bayes_sideswipe") / "schemas" / f"test_record-{SCHEMA_VERSION}.json").read_text("utf-8")
    spec = json.loads(text)
    Draft202012Validator.check_schema(spec)
    assert spec["x-version"] == SCHEMA_VERSION
    assert spec["additionalProperties"] is False
    assert set(spec["required"]) == {"test_id", "configuration", "v0"}
    si = {"length": "m", "mass": "kg", "speed": "m/s", "angle": "rad", "yaw_rate": "rad/s", "inertia": "kg*m^2", "impulse": "N*s", "dimensionless": ""}
    for name, prop in spec["properties"].items():
        assert prop["description"], name
        if prop["type"] == "number":
            assert si[prop["x-kind"]] == prop["x-unit"], name
        else:
            assert "x-kind" not in prop, name
    for columns in spec["x-measurement-sets"].values():
        assert set(columns) <= set(spec["properties"])


def test_docs_table_lists_every_column():
    docs = DOCS.read_text("utf-8")
    for name in schema()["properties"]:
        assert f"| `{name}` |" in docs, name


def test_docs_examples_validate():
    blocks = re.findall(r"```csv\n(.*?)```", DOCS.read_text("utf-8"), flags=re.S)
    assert len(blocks) == 2
    for i, block in enumerate(blocks):
        header, *rows = [line.split(",") for line in block.strip().splitlines()]
        df = validate_records(pd.DataFrame(rows, columns=header), source=f"docs example {i}")
        assert len(df) == len(rows)
