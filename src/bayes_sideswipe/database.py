"""The shipped IIHS small-overlap database (Brach, Brach & Pongetti, Appendix 2).

* :func:`load_barrier_tests`: Appendix 2, Part 1, the 41 vehicle-to-barrier
  tests (``data/iihs_barrier.csv``);
* :func:`load_vehicle_tests`: Appendix 2, Part 2, the 9 vehicle-to-vehicle
  tests, one row per vehicle (``data/iihs_vehicle.csv``);
* :func:`load_cf11002`: the full input set of the worked example, Tables 1
  and 2 (``data/cf11002_table2.yaml``);
* :func:`database_hash`: sha256 of the shipped CSVs (and of the added tests,
  if any), for provenance;
* :func:`load_added_tests`, :func:`append_text`: the append-only file of tests
  added by ``priors update`` (``priors/database/added_tests.csv``).

The CSVs keep the paper's numbers as printed, in its units (ft, ft/s, deg,
deg/s, %), with the unit in each header; they are read through
:func:`bayes_sideswipe.records.read_test_records` like any user file, so they
come back in SI. ``data/PROVENANCE.md`` says where every number comes from.

Sign convention (package frame, stated in :mod:`bayes_sideswipe.records`):
x along the vehicle's initial heading, y to its left, yaw counter-clockwise
positive seen from above; the IIHS barrier engages the left front (phi > 0).
The paper reports reductions and magnitudes: ΔVx = v0 - V_x (positive), ΔVy
the lateral change (the car is pushed to its right, -y), Ω positive. The
measured post-impact velocities are therefore

    vx_post = v0 - dvx_reported,  vy_post = -dvy_reported,  omega_post = +omega,

and the reported columns are kept beside them. The vehicle-to-vehicle table
prints only ΔV and Ω, so its rows have no ``vx_post``/``vy_post``.
"""

import hashlib
from importlib import resources
from pathlib import Path

from .records import read_test_records
from .units import to_si

BARRIER_CSV = "iihs_barrier.csv"
VEHICLE_CSV = "iihs_vehicle.csv"
CF11002_YAML = "cf11002_table2.yaml"
ADDED_TESTS = Path("database") / "added_tests.csv"
"""The append-only file of added tests, relative to a priors folder."""


def _data(name):
    return resources.files("bayes_sideswipe").joinpath("data", name)


def _read(name):
    with resources.as_file(_data(name)) as path:
        return read_test_records(path)


def load_barrier_tests():
    """Appendix 2, Part 1: 41 vehicle-to-barrier tests, SI, one row per test.

    ``group`` is 'sideswipe' (24 + CF11006) or 'non_sideswipe' (16);
    ``outlier`` is True only for CF11006, which the paper excludes from its
    statistics (Data Analysis, "Test Outlier").
    """
    return _read(BARRIER_CSV)


def load_vehicle_tests():
    """Appendix 2, Part 2: 9 vehicle-to-vehicle tests, 18 rows (vehicles a, b), SI.

    ``overlap`` is missing for the two 15° oblique tests (CF10012, CF10013),
    whose ``relative_heading`` is 15° (0 for the others).
    """
    return _read(VEHICLE_CSV)


def load_cf11002():
    """Table 2 (with Table 1's CG data) for test CF11002, as a dict of SI floats.

    US values are used where both systems are printed (see the notes in the
    YAML file): v0 = 58.60 ft/s, lengths in ft, post-impact velocities from
    ft/s. V_x, printed -6.13 m/s, is read as +6.13 m/s forward (Appendix 2:
    ΔVx = 38.49 = 58.60 - 20.11 ft/s), and V_y is turned into the package frame
    (pushed right: negative). ``phi, e, mu_frac, d, gamma`` are the paper's
    fitted and calculated values.
    """
    import yaml

    table = yaml.safe_load(_data(CF11002_YAML).read_text("utf-8"))["table_2"]
    inputs, varied, calc = table["inputs"], table["varied"], table["calculated"]

    def us(entry, kind):
        return to_si(entry["us"], kind, where=f"{CF11002_YAML}: {entry['name']}")

    def value(entry, kind):
        return to_si(entry["value"], kind, where=f"{CF11002_YAML}: {entry['name']}")

    return {
        "mass": to_si(inputs["m"]["si"], "mass"),  # 1619 kg; 111 lb-s^2/ft is its 3-digit rounding
        "yaw_inertia": to_si(inputs["I"]["si"], "inertia"),  # see note 5 of the YAML file
        "v0": us(inputs["v_x"], "speed"),
        "vy0": us(inputs["v_y"], "speed"),
        "omega0": 0.0,
        "heading": value(inputs["theta"], "angle"),
        "front_to_cg": us(inputs["C"], "length"),
        "overall_width": us(inputs["O_W"], "length"),
        "windshield_base": us(inputs["W_B"], "length"),
        "windshield_top": us(inputs["W_T"], "length"),
        "front_to_a_pillar": us(inputs["A_P"], "length"),
        "overlap_length": us(inputs["O_L"], "length"),
        "vx_post": abs(us(inputs["V_1x"], "speed")),  # forward, not backward: note 2
        "vy_post": -abs(us(inputs["V_1y"], "speed")),  # pushed to the right: note 3
        "omega_post": abs(value(inputs["Omega_1"], "yaw_rate")),  # counter-clockwise
        "phi": value(varied["phi_1"], "angle"),
        "e": value(varied["e"], "dimensionless"),
        "mu_frac": value(varied["mu_over_mu0"], "dimensionless"),
        "d": us(calc["d_1"], "length"),
        "gamma": value(calc["Gamma"], "angle"),
    }


def database_hash(added_bytes=b""):
    """sha256 (hex) of the shipped CSVs' bytes, barrier then vehicle table, then ``added_bytes``.

    ``added_bytes`` is the content of the added-tests file (empty: none, and the
    hash is that of the shipped CSVs alone, as in the v1 and v2 prior files).
    """
    digest = hashlib.sha256()
    for name in (BARRIER_CSV, VEHICLE_CSV):
        digest.update(_data(name).read_bytes())
    digest.update(added_bytes)
    return digest.hexdigest()


def added_tests_path(priors_dir):
    """``priors_dir / database / added_tests.csv``."""
    return Path(priors_dir) / ADDED_TESTS


def load_added_tests(priors_dir):
    """(records in SI, raw bytes) of the added-tests file; ``(None, b"")`` if there is none."""
    path = added_tests_path(priors_dir)
    if not path.is_file():
        return None, b""
    raw = path.read_bytes()
    return read_test_records(path), raw


def append_text(old_bytes, header, lines):
    """The bytes of an append-only CSV after appending ``lines`` (str rows, no newline).

    ``old_bytes`` empty: a new file, ``header`` first. Otherwise the old bytes are
    kept verbatim as the prefix (append-only), and ``header`` must equal the
    file's first line.
    """
    from .errors import RecordError

    if not old_bytes:
        return (header + "\n" + "".join(line + "\n" for line in lines)).encode("utf-8")
    first = old_bytes.decode("utf-8").splitlines()[0]
    if first != header:
        raise RecordError(f"added-tests file: header {first!r} differs from the expected {header!r}")
    if not old_bytes.endswith(b"\n"):
        raise RecordError("added-tests file: does not end with a newline; refusing to append to a damaged file")
    return old_bytes + "".join(line + "\n" for line in lines).encode("utf-8")
