"""Case files: the shipped cases, resolve(), and every class of bad input."""

import json
import math
import re
import subprocess
import sys
from dataclasses import FrozenInstanceError
from importlib import resources
from pathlib import Path

import pytest
import yaml

from bayes_sideswipe.case import (
    CASE_SCHEMA_VERSION,
    EVIDENCE_KINDS,
    Case,
    case_hash,
    gamma_to_global,
    load_case,
    resolve,
    schema,
)
from bayes_sideswipe.errors import RecordError

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "cases"
DOCS = ROOT / "docs" / "case-files.md"
DEG = math.pi / 180
KMH = 1 / 3.6
FT = 0.3048

# A small valid vehicle-to-vehicle case; the bad cases below edit it.
GOOD = """\
schema_version: "1.0"
configuration: vehicle
vehicles:
  - name: truck
    mass: "2400 kg"
    radius_of_gyration: "1.65 m"
    heading: "180 deg"
    impact_centre: {d: "2.43 m", phi: "19 deg"}
    speed: {unknown: true}
  - name: car
    mass: "1750 kg"
    yaw_inertia: "3679 kg*m^2"
    heading: "0 deg"
    impact_centre: {d: "1.75 m", phi: "23.6 deg"}
    speed: {known: "109.4 km/h"}
collision:
  prior_group: vehicle_any
evidence:
  - {kind: delta_v_long, vehicle: car, value: "-32.5 km/h"}
  - {kind: departure_angle, vehicle: truck, value: "167.4 deg"}
"""

LINE = re.compile(r"^  - (?P<file>.+?): (?P<path>\S+|\(top level\)): (?P<what>.+); expected (?P<expected>.+) \[(schema|meaning)\]$")


def write(tmp_path, text, name="case.yaml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def problems_of(tmp_path, text, name="bad_case.yaml"):
    """The RecordError message for ``text``; checks that every line names the file and a key path."""
    path = write(tmp_path, text, name)
    with pytest.raises(RecordError) as info:
        load_case(path)
    message = str(info.value)
    first, *lines = message.splitlines()
    assert first.startswith(f"{path}: ") and f"case-{CASE_SCHEMA_VERSION}" in first
    assert lines, message
    for line in lines:
        assert LINE.match(line), line
        assert LINE.match(line)["file"] == str(path)
    return message


def edit(old, new, text=GOOD):
    assert old in text, old
    return text.replace(old, new, 1)


# --------------------------------------------------------------------------
# the shipped cases


def test_pickup_crossover_loads_in_si():
    case = load_case(CASES / "pickup_crossover.yaml")
    assert isinstance(case, Case)
    assert case.configuration == "vehicle"
    pickup, crossover = case.vehicles
    assert (pickup.name, crossover.name) == ("pickup", "crossover")
    assert pickup.heading == pytest.approx(math.pi)
    assert crossover.heading == 0.0
    assert pickup.phi > 0 and crossover.phi > 0  # both left front corners
    assert pickup.mass == 2400.0
    assert pickup.inertia == pytest.approx(1.65**2 * 2400)
    assert pickup.d == pytest.approx(2.43)
    assert pickup.phi == pytest.approx(19 * DEG)
    assert pickup.speed.known is None
    assert (pickup.speed.prior_low, pickup.speed.prior_high) == pytest.approx((0.0, 200 * KMH))
    ev = {(e.kind, case.vehicles[e.vehicle].name): e for e in case.evidence}
    assert ev["speed", "crossover"].value == pytest.approx(30.389, abs=1e-3)  # 109.4 km/h
    assert ev["speed", "crossover"].sigma == pytest.approx(1 * KMH)
    assert ev["delta_v_long", "crossover"].value == pytest.approx(-32.5 * KMH)
    assert ev["delta_v_long", "crossover"].sigma == pytest.approx(3.25 * KMH)  # 10 % of |value|
    assert ev["departure_angle", "pickup"].value == pytest.approx(167.4 * DEG)
    assert ev["departure_angle", "crossover"].value == pytest.approx(-8.1 * DEG)
    assert ev["departure_angle", "pickup"].sigma == pytest.approx(3 * DEG)
    assert "49 CFR 563.8" in ev["speed", "crossover"].sigma_source
    assert "49 CFR 563.8" in ev["delta_v_long", "crossover"].sigma_source
    assert "not a regulation" in ev["departure_angle", "pickup"].sigma_source
    c = case.collision
    assert c.prior_group == "vehicle_any"
    assert c.e_bounds == (0.0, 0.5)
    assert c.mu_frac_bounds == pytest.approx((0.05, 1.0))
    assert c.gamma_bounds == pytest.approx((70 * DEG, 90 * DEG))
    assert "not give the vehicle data" in pickup.assumptions


def test_cf11002_loads_table_2_values():
    case = load_case(CASES / "cf11002.yaml")
    assert case.configuration == "barrier"
    (fusion,) = case.vehicles
    assert fusion.mass == 1619.0
    assert fusion.inertia == pytest.approx(3166.3)
    assert fusion.d == pytest.approx(4.14 * FT)
    assert fusion.phi == pytest.approx(29.00 * DEG)
    assert fusion.speed.known is None
    assert fusion.speed.prior_high == pytest.approx(150 * KMH)
    assert case.collision.prior_group == "barrier_sideswipe"
    ev = {e.kind: e for e in case.evidence}
    assert set(ev) == {"delta_v_long", "delta_v_lat", "yaw_rate"}  # the speed is not evidence
    assert ev["delta_v_long"].value == pytest.approx(-38.49 * FT)
    assert ev["delta_v_lat"].value == pytest.approx(-10.69 * FT)
    assert ev["yaw_rate"].value == pytest.approx(102.75 * DEG)
    assert ev["yaw_rate"].sigma == pytest.approx(5 * DEG)
    assert all(e.sigma_source == "case file" for e in case.evidence)
    assert "17.86 m/s" in case.description


@pytest.mark.parametrize("name", ["pickup_crossover.yaml", "cf11002.yaml"])
def test_resolve_round_trips_through_yaml(name):
    case = load_case(CASES / name)
    resolved = resolve(case)
    text = yaml.safe_dump(resolved, sort_keys=False)
    assert yaml.safe_load(text) == resolved
    assert resolved["schema_version"] == CASE_SCHEMA_VERSION
    assert resolved["provenance"]["sha256"] == case_hash(CASES / name) == case.sha256
    for vehicle in resolved["vehicles"]:
        assert vehicle["mass"]["unit"] == "kg"
        assert vehicle["heading"]["unit"] == "rad"
        assert vehicle["travel_angle"] == {"value": 0.0, "unit": "rad"}  # default written out
    for item in resolved["evidence"]:
        assert item["sigma"]["value"] > 0 and item["sigma_source"]
    assert resolved["sampler"]["chains"] == 4


def test_resolve_fills_defaults(tmp_path):
    resolved = resolve(load_case(write(tmp_path, GOOD)))
    bounds = resolved["collision"]["bounds"]
    assert (bounds["e"]["low"], bounds["e"]["high"]) == (0.0, 1.0)
    assert (bounds["mu_frac"]["low"], bounds["mu_frac"]["high"]) == (0.05, 1.0)
    assert bounds["gamma"]["high"] == pytest.approx(math.pi / 2)
    truck = resolved["vehicles"][0]
    assert truck["speed"]["prior"]["high"]["value"] == pytest.approx(250 * KMH)
    assert resolved["vehicles"][1]["speed"] == {"known": {"value": pytest.approx(109.4 * KMH), "unit": "m/s"}}
    assert resolved["sampler"] == {"chains": 4, "warmup": 1000, "draws": 1000, "seed": 0,
                                   "chain_method": "vectorized", "target_accept": 0.9}
    assert resolved["name"] == "case"  # the file stem
    assert resolved["collision"]["priors"] == {"file": None, "version": None}


def test_gamma_test_frame_to_global(tmp_path):
    case = load_case(CASES / "pickup_crossover.yaml")
    # Pickup heading 180 deg, struck on its left (phi > 0): Γ_global = 180 + Γ_test.
    assert gamma_to_global(case, 80 * DEG) == pytest.approx(260 * DEG)
    barrier = load_case(CASES / "cf11002.yaml")
    assert gamma_to_global(barrier, 74.63 * DEG) == pytest.approx(74.63 * DEG)  # the test frame itself
    right = load_case(write(tmp_path, edit('phi: "19 deg"', 'phi: "-19 deg"')))
    assert gamma_to_global(right, 80 * DEG) == pytest.approx(100 * DEG)


def test_case_is_frozen():
    case = load_case(CASES / "cf11002.yaml")
    with pytest.raises(FrozenInstanceError):
        case.vehicles[0].mass = 1.0


def test_units_and_defaults(tmp_path):
    text = edit('mass: "2400 kg"', 'mass: 2400')  # bare numbers are SI
    text = edit('heading: "180 deg"', 'heading: "-180 deg"\n    travel_angle: "2 deg"', text)
    text = edit('radius_of_gyration: "1.65 m"', 'curb_mass: "2200 kg"\n    curb_yaw_inertia: "5900 kg*m^2"', text)
    text = edit('{kind: delta_v_long, vehicle: car, value: "-32.5 km/h"}',
                '{kind: delta_v_long, vehicle: car, value: "-20.2 mph", sigma: "5 %"}', text)
    text += "  - {kind: yaw_rate, vehicle: truck, value: \"-30 deg/s\", sigma: \"0.1 rad/s\", source: video}\n"
    text += "sampler: {chains: 2, draws: 50, chain_method: sequential}\n"
    case = load_case(write(tmp_path, text))
    truck = case.vehicles[0]
    assert truck.mass == 2400.0
    assert truck.heading == pytest.approx(math.pi)  # normalised to (-pi, pi]
    assert truck.travel_angle == pytest.approx(2 * DEG)
    assert truck.inertia == pytest.approx(5900 / 2200 * 2400)  # Eq. 2
    assert "Eq. 2" in truck.inertia_source
    ev = {e.kind: e for e in case.evidence}
    assert ev["delta_v_long"].value == pytest.approx(-20.2 * 0.44704)
    assert ev["delta_v_long"].sigma == pytest.approx(0.05 * 20.2 * 0.44704)
    assert ev["delta_v_long"].sigma_source == "case file (5 % of |value|)"
    assert ev["yaw_rate"].sigma == pytest.approx(0.1) and ev["yaw_rate"].source == "video"
    assert case.sampler.chains == 2 and case.sampler.draws == 50 and case.sampler.warmup == 1000


def test_priors_file_relative_to_case_folder(tmp_path):
    (tmp_path / "priors").mkdir()
    (tmp_path / "priors" / "mine.yaml").write_text("{}\n")
    text = edit("prior_group: vehicle_any", "prior_group: vehicle_any\n  priors: {file: priors/mine.yaml, version: 2}")
    case = load_case(write(tmp_path, text))
    assert case.collision.priors_file == str((tmp_path / "priors" / "mine.yaml").resolve())
    assert case.collision.priors_version == 2


def test_no_jax_import():
    code = ("import sys; from bayes_sideswipe.case import load_case; load_case(sys.argv[1]); "
            "print(sorted(m for m in ('jax', 'numpyro') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code, str(CASES / "cf11002.yaml")], capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip() == "[]"


# --------------------------------------------------------------------------
# bad input: every message names the file and the key path


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.yaml"
    with pytest.raises(RecordError, match=r"nowhere\.yaml: cannot read the case file .*expected an existing"):
        load_case(path)
    with pytest.raises(RecordError, match="nowhere.yaml"):
        case_hash(path)


def test_unknown_key_suggests_close_match(tmp_path):
    message = problems_of(tmp_path, edit('{d: "1.75 m", phi: "23.6 deg"}', '{d: "1.75 m", phi: "23.6 deg", dd: 3}'))
    assert "vehicles[1].impact_centre.dd: unknown key 'dd' (did you mean 'd'?); expected one of the keys d, phi" in message


def test_unknown_top_level_key(tmp_path):
    message = problems_of(tmp_path, GOOD + "evidnce: []\n")
    assert "evidnce: unknown key 'evidnce' (did you mean 'evidence'?)" in message


def test_missing_required_field(tmp_path):
    message = problems_of(tmp_path, edit('    mass: "1750 kg"\n', ""))
    assert "vehicles[1].mass: missing required key 'mass'; expected Mass at the time of the crash" in message
    assert "a mass such as '2400 kg'" in message


def test_missing_schema_version(tmp_path):
    message = problems_of(tmp_path, edit('schema_version: "1.0"\n', ""))
    assert "schema_version: missing required key 'schema_version'" in message
    message = problems_of(tmp_path, edit('schema_version: "1.0"', 'schema_version: "2.0"'))
    assert "schema_version: got '2.0'; expected one of '1.0', '1.1'" in message


def test_wrong_type(tmp_path):
    message = problems_of(tmp_path, edit("name: car", "name: [car]"))
    assert "vehicles[1].name: got ['car'] (a list); expected a string" in message


def test_bad_unit_string(tmp_path):
    message = problems_of(tmp_path, edit('known: "109.4 km/h"', 'known: "very fast"'))
    assert ("vehicles[1].speed.known: got 'very fast', which is not a number with a unit; "
            "expected a speed such as '109.4 km/h'") in message


@pytest.mark.parametrize("bad, why", [
    ("109,4 km/h", "contains a comma"),
    ("109.4 kmph", "kilo-mile per hour"),
])
def test_unit_traps_refused(tmp_path, bad, why):
    message = problems_of(tmp_path, edit('known: "109.4 km/h"', f'known: "{bad}"'))
    assert "vehicles[1].speed.known" in message and why in message


def test_wrong_dimension(tmp_path):
    message = problems_of(tmp_path, edit('known: "109.4 km/h"', 'known: "3 kg"'))
    assert ("vehicles[1].speed.known: got '3 kg', which is a mass; expected a speed such as '109.4 km/h' "
            "(a bare number is read in m/s)") in message


def test_angle_unit_where_a_fraction_is_expected(tmp_path):
    # pint counts the radian as dimensionless; the case reader does not.
    message = problems_of(tmp_path, edit("prior_group: vehicle_any", 'prior_group: vehicle_any\n  bounds: {e: [0, "5 deg"]}'))
    assert "collision.bounds.e[1]: got '5 deg', which is an angle; expected a fraction" in message


def test_bare_number_angle_refused(tmp_path):
    message = problems_of(tmp_path, edit('heading: "180 deg"', "heading: 180"))
    assert ("vehicles[0].heading: got the bare number 180; expected an angle with its unit, such as '167.4 deg' "
            "(bare numbers are refused: degrees and radians are too easily confused)") in message


def test_bare_number_angle_refused_in_evidence(tmp_path):
    message = problems_of(tmp_path, edit('value: "167.4 deg"', "value: 167.4"))
    assert "evidence[1].value: got the bare number 167.4; expected an angle with its unit" in message


@pytest.mark.parametrize("old, new, path, expected", [
    ('mass: "2400 kg"', 'mass: "-1 kg"', "vehicles[0].mass", "got -1 kg; expected a value > 0"),
    ('mass: "2400 kg"', "mass: -1", "vehicles[0].mass", "got -1 kg; expected a value > 0"),
    ('radius_of_gyration: "1.65 m"', 'radius_of_gyration: "0 m"', "vehicles[0].radius_of_gyration", "expected a value > 0"),
    ('d: "2.43 m"', 'd: "-0.1 m"', "vehicles[0].impact_centre.d", "expected a value >= 0"),
    ('phi: "19 deg"', 'phi: "200 deg"', "vehicles[0].impact_centre.phi", "expected an angle in (-180, 180] deg"),
    ('phi: "19 deg"', 'phi: "-180 deg"', "vehicles[0].impact_centre.phi", "expected an angle in (-180, 180] deg"),
    ('phi: "19 deg"', 'phi: "0 deg"', "vehicles[0].impact_centre.phi", "expected a non-zero angle"),
    ('known: "109.4 km/h"', 'known: "-5 km/h"', "vehicles[1].speed.known", "expected a value >= 0"),
    ("speed: {unknown: true}", 'speed: {unknown: true, prior: {low: "100 km/h", high: "50 km/h"}}',
     "vehicles[0].speed.prior", "expected low < high"),
    ("speed: {unknown: true}", 'speed: {unknown: true, prior: {low: "-1 km/h"}}',
     "vehicles[0].speed.prior.low", "expected a value >= 0"),
    ('value: "-32.5 km/h"}', 'value: "-32.5 km/h", sigma: 0}', "evidence[0].sigma", "expected sigma > 0"),
    ('value: "167.4 deg"}', 'value: "167.4 deg", sigma: "0 deg"}', "evidence[1].sigma", "expected sigma > 0"),
])
def test_impossible_values(tmp_path, old, new, path, expected):
    message = problems_of(tmp_path, edit(old, new))
    assert f"{path}: " in message and expected in message, message


@pytest.mark.parametrize("bounds, path, expected", [
    ("{e: [0, 1.5]}", "collision.bounds.e", "got [0, 1.5]; expected bounds within [0, 1]"),
    ("{e: [0.5, 0.2]}", "collision.bounds.e", "expected low < high"),
    ("{mu_frac: [5, 100]}", "collision.bounds.mu_frac", "write '5 %' for a percentage"),
    ('{mu_frac: ["0 %", "50 %"]}', "collision.bounds.mu_frac", "within (0, 1]"),
    ('{gamma: ["70 deg", "100 deg"]}', "collision.bounds.gamma", "got [70 deg, 100 deg]; expected bounds within [0, 90] deg"),
    ("{gamma: [70, 90]}", "collision.bounds.gamma[0]", "got the bare number 70"),
    ("{e: [0, 0.3, 0.5]}", "collision.bounds.e", "got a list of 3 items; expected a list of two values, [low, high]"),
])
def test_bad_bounds(tmp_path, bounds, path, expected):
    message = problems_of(tmp_path, edit("prior_group: vehicle_any", f"prior_group: vehicle_any\n  bounds: {bounds}"))
    assert f"{path}: " in message and expected in message, message


def test_evidence_names_missing_vehicle(tmp_path):
    message = problems_of(tmp_path, edit("vehicle: truck", "vehicle: trukc"))
    assert ("evidence[1].vehicle: got 'trukc', which names no vehicle (did you mean 'truck'?); "
            "expected the name of a vehicle: 'truck', 'car'") in message


def test_duplicate_vehicle_names(tmp_path):
    message = problems_of(tmp_path, edit("name: car", "name: truck"))
    assert "vehicles[1].name: name 'truck' is already used by vehicles[0]; expected a unique name" in message


def test_barrier_with_two_vehicles(tmp_path):
    text = edit("configuration: vehicle", "configuration: barrier")
    message = problems_of(tmp_path, edit("prior_group: vehicle_any", "prior_group: barrier_any", text))
    assert ("vehicles: got 2 vehicles for configuration 'barrier'; "
            "expected exactly 1 (the barrier itself is not listed)") in message


def test_prior_group_must_match_configuration(tmp_path):
    message = problems_of(tmp_path, edit("prior_group: vehicle_any", "prior_group: barrier_sideswipe"))
    assert ("collision.prior_group: got 'barrier_sideswipe' for configuration 'vehicle'; expected one of "
            "'vehicle_sideswipe', 'vehicle_non_sideswipe', 'vehicle_any'") in message


def test_unknown_prior_group(tmp_path):
    message = problems_of(tmp_path, edit("prior_group: vehicle_any", "prior_group: vehicle_sideswip"))
    assert "collision.prior_group: got 'vehicle_sideswip' (did you mean 'vehicle_sideswipe'," in message


def test_no_unknown_speed(tmp_path):
    message = problems_of(tmp_path, edit("speed: {unknown: true}", 'speed: {known: "60 km/h"}'))
    assert "vehicles: every speed is known: there is nothing to reconstruct; expected at least one vehicle" in message


def test_speed_known_and_unknown(tmp_path):
    message = problems_of(tmp_path, edit("speed: {unknown: true}", 'speed: {unknown: true, known: "60 km/h"}'))
    assert "vehicles[0].speed: gives both 'known' and 'unknown'" in message
    message = problems_of(tmp_path, edit("speed: {unknown: true}", "speed: {unknown: false}"))
    assert "vehicles[0].speed.unknown: got false; expected unknown: true" in message


def test_speed_evidence_on_a_known_speed(tmp_path):
    message = problems_of(tmp_path, GOOD + '  - {kind: speed, vehicle: car, value: "109.4 km/h"}\n')
    assert "evidence[2]: speed evidence for 'car', whose speed is fixed (speed.known)" in message


def test_inertia_given_twice_or_not_at_all(tmp_path):
    message = problems_of(tmp_path, edit('radius_of_gyration: "1.65 m"', 'radius_of_gyration: "1.65 m"\n    yaw_inertia: 6500'))
    assert "vehicles[0]: the yaw inertia is given 2 ways (yaw_inertia, radius_of_gyration)" in message
    message = problems_of(tmp_path, edit('    radius_of_gyration: "1.65 m"\n', ""))
    assert "vehicles[0]: no yaw inertia is given; expected exactly one of yaw_inertia, radius_of_gyration" in message
    message = problems_of(tmp_path, edit('radius_of_gyration: "1.65 m"', 'curb_mass: "2200 kg"'))
    assert "vehicles[0].curb_mass: curb_mass is given without curb_yaw_inertia" in message


def test_duplicate_evidence(tmp_path):
    message = problems_of(tmp_path, GOOD + '  - {kind: delta_v_long, vehicle: car, value: "-30 km/h"}\n')
    assert "evidence[2]: duplicates evidence[0] (delta_v_long of 'car'); expected each (kind, vehicle) once" in message


def test_no_evidence(tmp_path):
    message = problems_of(tmp_path, GOOD.split("evidence:")[0] + "evidence: []\n")
    assert "evidence: got an empty list; expected at least one evidence item" in message


@pytest.mark.parametrize("kind, value", [("yaw_rate", '"30 deg/s"'), ("post_speed", '"10 km/h"')])
def test_sigma_required_without_documented_default(tmp_path, kind, value):
    message = problems_of(tmp_path, GOOD + f"  - {{kind: {kind}, vehicle: truck, value: {value}}}\n")
    assert f"evidence[2].sigma: no sigma for {kind} evidence, which has no documented default" in message


def test_delta_v_magnitude_must_be_nonnegative(tmp_path):
    message = problems_of(tmp_path, GOOD + '  - {kind: delta_v, vehicle: car, value: "-3 km/h"}\n')
    assert "evidence[2].value: got -0.833333 m/s = -3 km/h; expected delta_v >= 0 (a magnitude)" in message


def test_bad_sampler(tmp_path):
    message = problems_of(tmp_path, GOOD + "sampler: {chains: 0, draws: 0, chain_method: parallell}\n")
    assert "sampler.chains: got 0; expected chains >= 1 [meaning]" in message
    assert "sampler.draws: got 0; expected draws >= 1" in message
    assert "sampler.chain_method: got 'parallell' (did you mean 'parallel'?)" in message


def test_missing_priors_file(tmp_path):
    text = edit("prior_group: vehicle_any", "prior_group: vehicle_any\n  priors: {file: none.yaml}")
    message = problems_of(tmp_path, text)
    assert "collision.priors.file: got 'none.yaml', but" in message and "is not a file" in message


def test_all_problems_reported_together(tmp_path):
    text = edit('mass: "2400 kg"', 'mass: "-1 kg"')
    text = edit('heading: "0 deg"', "heading: 0", text)
    text = edit("vehicle: truck", "vehicle: nobody", text)
    message = problems_of(tmp_path, text)
    assert message.splitlines()[0].endswith(f"3 problems in case file (schema case-{CASE_SCHEMA_VERSION}, see docs/case-files.md):")
    # schema problems first, then meaning
    assert message.index("vehicles[1].heading") < message.index("vehicles[0].mass")
    assert "evidence[1].vehicle" in message


def test_yaml_errors(tmp_path):
    with pytest.raises(RecordError, match=r"bad\.yaml: line \d+, column \d+: invalid YAML"):
        load_case(write(tmp_path, "vehicles: [\n", "bad.yaml"))
    with pytest.raises(RecordError, match=r"dup\.yaml: line 3, column 1: invalid YAML: key 'configuration' is given twice"):
        load_case(write(tmp_path, GOOD.replace("vehicles:", "configuration: barrier\nvehicles:", 1), "dup.yaml"))
    with pytest.raises(RecordError, match=r"empty\.yaml: \(top level\): the file is empty"):
        load_case(write(tmp_path, "", "empty.yaml"))
    message = problems_of(tmp_path, "- just\n- a list\n")
    assert "(top level): got ['just', 'a list'] (a list); expected a mapping" in message


# --------------------------------------------------------------------------
# the schema and the docs


def test_schema_shipped_and_strict():
    text = resources.files("bayes_sideswipe").joinpath("schemas", f"case-{CASE_SCHEMA_VERSION}.json").read_text("utf-8")
    spec = json.loads(text)
    assert spec == schema() and spec["x-version"] == CASE_SCHEMA_VERSION

    def objects(node):
        if isinstance(node, dict):
            if node.get("type") == "object":
                yield node
            for value in node.values():
                yield from objects(value)
        elif isinstance(node, list):
            for value in node:
                yield from objects(value)

    found = list(objects(spec))
    assert len(found) >= 9
    assert all(o.get("additionalProperties") is False for o in found)


def _keys(node, spec):
    """Every property name of the schema, following $refs."""
    seen = set()

    def walk(n):
        if isinstance(n, dict):
            if "$ref" in n:
                walk(spec["$defs"][n["$ref"].rsplit("/", 1)[-1]])
            for name, prop in n.get("properties", {}).items():
                if name not in seen:
                    seen.add(name)
                    walk(prop)
            if "items" in n:
                walk(n["items"])

    walk(node)
    return seen


def test_docs_name_every_key_and_evidence_kind():
    docs = DOCS.read_text("utf-8")
    spec = schema()
    for key in _keys(spec, spec):
        assert re.search(rf"`([\w.]+\.)?{key}`", docs), key  # `d` or `impact_centre.d`
    for kind in EVIDENCE_KINDS:
        assert f"`{kind}`" in docs, kind
    assert "49 CFR 563.8" in docs


def test_docs_example_loads(tmp_path):
    blocks = re.findall(r"```yaml\n(.*?)```", DOCS.read_text("utf-8"), flags=re.S)
    assert blocks
    case = load_case(write(tmp_path, blocks[0], "docs_example.yaml"))
    assert case.vehicles


# --------------------------------------------------------------------------
# collision.effects (schema 1.1)

EFFECTS_YAML = """  effects:
    - effect: tire_impulse
      params:
        - {name: tau, mean: 0.5, sd: 0.1}
    - effect: contact_moment
      params:
        - {name: lam, value: 0.05}
"""


def _with_effects(text, effects=EFFECTS_YAML, version="1.1"):
    text = text.replace('schema_version: "1.0"', f'schema_version: "{version}"')
    return text.replace("collision:\n", "collision:\n" + effects, 1)


def test_case_effects_are_loaded_with_their_settings(tmp_path):
    case = load_case(write(tmp_path, _with_effects(GOOD)))
    tire, moment = case.collision.effects
    assert tire.effect == "tire_impulse" and tire.normal == (("tau", 0.5, 0.1),) and tire.fixed == ()
    assert moment.fixed == (("lam", 0.05),)
    assert resolve(case)["collision"]["effects"][1] == {"effect": "contact_moment",
                                                        "params": [{"name": "lam", "value": 0.05}]}


def test_effect_file_is_read_from_the_case_folder(tmp_path):
    (tmp_path / "push.py").write_text(
        "import numpyro.distributions as dist\n"
        "from bayes_sideswipe import pim\nfrom bayes_sideswipe.effects import Param\n"
        "class Push:\n    name, stage = 'push', 'impulse'\n"
        "    params = (Param('p', 'N s', dist.Normal(0.0, 1.0), 0.0, -10.0, 10.0),)\n"
        "    def apply(self, c, p):\n        return pim.ExtraImpulse(0 * c.normal, 0.0 * p['p'], 0 * c.normal, 0.0 * p['p'])\n"
        "EFFECT = Push()\n")
    case = load_case(write(tmp_path, _with_effects(GOOD, "  effects:\n    - effect: push.py\n")))
    assert case.collision.effects[0].effect == str((tmp_path / "push.py").resolve())


@pytest.mark.parametrize("effects, where, expected", [
    ("  effects:\n    - effect: marker_offset\n", "collision.effects[0].effect", "impulse- or motion-stage"),
    ("  effects:\n    - effect: nope.py\n", "collision.effects[0].effect", ".py file defining one EFFECT"),
    ("  effects:\n    - effect: tire_impulse\n      params:\n        - {name: tao, value: 1}\n",
     "collision.effects[0].params[0].name", "one of ['tau']"),
    ("  effects:\n    - effect: tire_impulse\n      params:\n        - {name: tau, value: -1}\n",
     "collision.effects[0].params[0]", "within [0.0, 5.0] m/s"),
    ("  effects:\n    - effect: tire_impulse\n      params:\n        - {name: tau, value: 1, mean: 1, sd: 1}\n",
     "collision.effects[0].params[0]", "either value, or mean and sd"),
])
def test_bad_effects_name_the_key(tmp_path, effects, where, expected):
    message = problems_of(tmp_path, _with_effects(GOOD, effects))
    assert "collision.effects" in message and where in message and expected in message, message


def test_effects_need_schema_1_1(tmp_path):
    message = problems_of(tmp_path, _with_effects(GOOD, version="1.0"))
    assert "schema_version" in message and "new in schema 1.1" in message


# --------------------------------------------------------------------------
# body-style defaults of the radius of gyration (issue 10, item 2)


def test_body_style_gives_a_default_radius_of_gyration_with_its_uncertainty(tmp_path):
    from bayes_sideswipe.case import body_styles

    style = body_styles()["styles"]["pickup"]
    text = edit('schema_version: "1.0"', 'schema_version: "1.2"')
    case = load_case(write(tmp_path, edit('radius_of_gyration: "1.65 m"', "body_style: pickup", text)))
    truck = case.vehicles[0]
    assert truck.inertia == pytest.approx(style["radius_of_gyration_m"] ** 2 * 2400)
    assert dict(truck.uncertainty)["radius_of_gyration"] == style["sd_m"]  # sampled, not exact
    assert "body_style pickup" in truck.inertia_source and "2 Appendix 2 barrier tests" in truck.inertia_source
    given = edit("    speed: {unknown: true}", '    speed: {unknown: true}\n    uncertainty: {radius_of_gyration: "0.2 m"}',
                 edit('radius_of_gyration: "1.65 m"', "body_style: pickup", text))
    assert dict(load_case(write(tmp_path, given)).vehicles[0].uncertainty)["radius_of_gyration"] == pytest.approx(0.2)
    message = problems_of(tmp_path, edit('radius_of_gyration: "1.65 m"', "body_style: hatchback", text))
    assert "vehicles[0].body_style" in message and "sedan" in message
    message = problems_of(tmp_path, edit('radius_of_gyration: "1.65 m"', 'radius_of_gyration: "1.65 m"\n    '
                                                                          "body_style: sedan", text))
    assert "the yaw inertia is given 2 ways (radius_of_gyration, body_style)" in message


def test_shipped_body_style_table_is_regenerated_from_appendix_2():
    """data/radius-of-gyration-by-body-style.yaml is exactly what the Appendix 2 radii give (never edited)."""
    from bayes_sideswipe.paper import body_style_text, radius_of_gyration_by_body_style

    shipped = resources.files("bayes_sideswipe").joinpath("data", "radius-of-gyration-by-body-style.yaml")
    assert shipped.read_text(encoding="utf-8") == body_style_text()
    doc = radius_of_gyration_by_body_style()
    sedan = doc["styles"]["sedan"]
    assert sedan["n"] >= 30 and 1.3 < sedan["radius_of_gyration_m"] < 1.5 and 0.03 < sedan["sd_m"] < 0.12
    enum = schema()["$defs"]["vehicle"]["properties"]["body_style"]["enum"]
    assert sorted(enum) == sorted(doc["styles"])
