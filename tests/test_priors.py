"""Group priors (bayes_sideswipe.priors) against the published numbers.

Source: Brach, Brach & Pongetti, "Analysis of High-Speed Sideswipe Collisions
Using Data from Small Overlap Tests" (SAE): Data Analysis ("Test Outlier",
"Sideswipe/Non-Sideswipe" for barrier and vehicle tests) and the summary rows
(AVERAGE, STD DEV, MIN, MAX) of Appendix 2, Parts 1 and 2.
"""

import math
import subprocess
import sys

import numpy as np
import pytest
import yaml
from scipy import stats

from bayes_sideswipe import database, priors
from bayes_sideswipe.errors import RecordError

FILE = "iihs-appendix2-v1.yaml"
REPO_FILE = priors.REPO_PRIORS_DIR / FILE
PACKAGE_FILE = priors.package_priors_dir() / FILE


@pytest.fixture(scope="module")
def fitted(barrier, vehicle):
    return priors.fit_group_priors(barrier, vehicle)


@pytest.fixture(scope="module")
def shipped():
    return priors.load_priors(version=1)


def group(fitted, name):
    return fitted["groups"][name]


# --------------------------------------------------------------------------
# the paper's statements, vehicle-to-barrier


def test_barrier_sideswipe_matches_data_analysis(fitted):
    g = group(fitted, "barrier_sideswipe")
    assert g["n"] == 24 and "CF11006" not in g["tests"]
    # "71.8% <= mu/mu0 <= 95.9%" (Data Analysis, Vehicle-to-Barrier, Sideswipe/Non-Sideswipe)
    assert g["mu_frac"]["min"] == pytest.approx(0.718, abs=1e-9)
    assert g["mu_frac"]["max"] == pytest.approx(0.959, abs=1e-9)
    # "70.7° <= Γ <= 77.6°"
    assert g["gamma"]["min_deg"] == pytest.approx(70.7, abs=1e-9)
    assert g["gamma"]["max_deg"] == pytest.approx(77.6, abs=1e-9)
    # Appendix 2 Part 1, sideswipe AVERAGE / STD DEV rows: e 0.137, 0.121; mu 87.3 %, 5.99 %; Γ 74.4°, 1.6°
    assert g["e"]["mean"] == pytest.approx(0.137, abs=5e-4)
    assert g["e"]["sd"] == pytest.approx(0.121, abs=5e-4)
    assert g["mu_frac"]["mean"] == pytest.approx(0.873, abs=5e-4)
    assert g["mu_frac"]["sd"] == pytest.approx(0.0599, abs=5e-5)
    assert g["gamma"]["mean_deg"] == pytest.approx(74.4, abs=0.05)
    assert g["gamma"]["sd_deg"] == pytest.approx(1.6, abs=0.05)


def test_barrier_non_sideswipe_matches_appendix2(fitted):
    g = group(fitted, "barrier_non_sideswipe")
    assert g["n"] == 16
    # "97.4% <= mu/mu0 <= 100%"; Part 1 non-sideswipe rows: e 0.107 ± 0.099, Γ 75.3° ± 1.5°
    assert (g["mu_frac"]["min"], g["mu_frac"]["max"]) == pytest.approx((0.974, 1.0), abs=1e-9)
    assert (g["e"]["mean"], g["e"]["sd"]) == pytest.approx((0.107, 0.099), abs=5e-4)
    assert (g["gamma"]["mean_deg"], g["gamma"]["sd_deg"]) == pytest.approx((75.3, 1.5), abs=0.05)


def test_all_barrier_e_within_published_range(fitted):
    # "the range of the coefficient of restitution is 0 <= e <= 0.3" (all 40 tests); the
    # Appendix 2 MAX rows print 0.305 and 0.279, so "0.3" is rounded.
    for name in ("barrier_sideswipe", "barrier_non_sideswipe"):
        e = group(fitted, name)["e"]
        assert e["min"] == 0.0 and e["max"] <= 0.305


def test_outlier_rule_reproduced_and_recorded(barrier, fitted):
    # "Test Outlier": all 41 tests e = 0.135 ± 0.130; CF11006 (0.555) is > 3 sd out;
    # without it 0.125 ± 0.112.
    e = barrier["e"].to_numpy()
    assert (e.mean(), e.std(ddof=1)) == pytest.approx((0.135, 0.130), abs=5e-4)
    cf11006 = barrier.loc[barrier.test_id == "CF11006", "e"].item()
    assert (cf11006 - e.mean()) / e.std(ddof=1) > 3
    kept = barrier.loc[~barrier.outlier.astype(bool), "e"].to_numpy()
    assert (kept.mean(), kept.std(ddof=1)) == pytest.approx((0.125, 0.112), abs=5e-4)
    assert fitted["excluded_tests"] == ["CF11006"]
    assert "CF11006" in fitted["outlier_rule"] and "3 sd" in fitted["outlier_rule"]


def test_outliers_kept_on_request(barrier, vehicle):
    kept = priors.fit_group_priors(barrier, vehicle, exclude_outliers=False)
    g = kept["groups"]["barrier_sideswipe"]
    assert g["n"] == 25 and "CF11006" in g["tests"] and g["e"]["max"] == 0.555
    assert kept["excluded_tests"] == [] and kept["outlier_rule"].startswith("none")


def test_sideswipe_mu_beta_covers_published_range(fitted):
    # "... a sideswipe will likely have an impulse ratio in the range 72% <= mu/mu0 <= 96%"
    a, b = priors.group_density_params(fitted, "barrier_sideswipe")["mu_frac"]
    lo, hi = stats.beta(a, b).interval(0.95)
    covered = max(0.0, min(hi, 0.959) - max(lo, 0.718)) / (0.959 - 0.718)
    assert covered > 0.85, (lo, hi)
    assert 0.70 < lo and hi < 0.98  # and does not spill far outside it


def test_non_sideswipe_mu_beta_mass_above_097(fitted):
    # "collisions for which mu > 0.97 mu0 can be characterized as a non-sideswipe"
    a, b = priors.group_density_params(fitted, "barrier_non_sideswipe")["mu_frac"]
    assert stats.beta(a, b).sf(0.97) > 0.95
    a, b = priors.group_density_params(fitted, "barrier_sideswipe")["mu_frac"]
    assert stats.beta(a, b).sf(0.97) < 0.05


# --------------------------------------------------------------------------
# the fit itself


def _one_per_test(df):
    return df.drop_duplicates("test_id")


@pytest.mark.parametrize("name", priors.GROUPS)
@pytest.mark.parametrize("quantity", ["e", "mu_frac"])
def test_beta_moments_equal_sample_moments(barrier, vehicle, fitted, name, quantity):
    config, kind = name.split("_", 1)
    df = _one_per_test(barrier if config == "barrier" else vehicle)
    x = df.loc[(df.group == kind) & ~df.outlier.astype(bool), quantity].to_numpy()
    dist = group(fitted, name)[quantity]
    beta = stats.beta(dist["a"], dist["b"])
    assert beta.mean() == pytest.approx(x.mean(), rel=1e-8)
    assert beta.std() == pytest.approx(x.std(ddof=1), rel=1e-8)
    assert (dist["min"], dist["max"], dist["mean"]) == pytest.approx((x.min(), x.max(), x.mean()), rel=1e-9)


@pytest.mark.parametrize("name", priors.GROUPS)
def test_gamma_normal_is_sample_mean_and_sd(barrier, vehicle, fitted, name):
    config, kind = name.split("_", 1)
    df = _one_per_test(barrier if config == "barrier" else vehicle)
    x = np.degrees(df.loc[(df.group == kind) & ~df.outlier.astype(bool), "gamma"].to_numpy())
    g = group(fitted, name)["gamma"]
    assert (g["mean_deg"], g["sd_deg"]) == pytest.approx((x.mean(), x.std(ddof=1)), rel=1e-9)


def test_vehicle_pairs_counted_once(fitted, vehicle):
    side, non = group(fitted, "vehicle_sideswipe"), group(fitted, "vehicle_non_sideswipe")
    assert (side["n"], non["n"]) == (6, 3)
    assert side["tests"] == ["CF09009", "CF10010", "CF11009", "CF11017", "CF11018", "CF11019"]
    assert non["tests"] == ["CF11011", "CF10012", "CF10013"]
    # Part 2's printed STD DEV rows count every vehicle, i.e. each test twice: e 0.065
    # (sideswipe) and Γ 19.4° (non-sideswipe) come back only with both rows ...
    rows = vehicle.loc[vehicle.group == "sideswipe", "e"].to_numpy()
    assert len(rows) == 12 and rows.std(ddof=1) == pytest.approx(0.065, abs=5e-4)
    rows = np.degrees(vehicle.loc[vehicle.group == "non_sideswipe", "gamma"].to_numpy())
    assert rows.std(ddof=1) == pytest.approx(19.4, abs=0.05)
    # ... the fit uses one per test, so its sds are larger; the means are the same.
    assert side["e"]["sd"] == pytest.approx(0.0681, abs=5e-5)
    assert side["e"]["mean"] == pytest.approx(0.0455, abs=1e-9)  # printed (rounded): 0.046
    assert non["gamma"]["sd_deg"] == pytest.approx(21.7, abs=0.05)
    assert non["gamma"]["mean_deg"] == pytest.approx(24.6, abs=0.05)
    # Vehicle-to-Vehicle, Sideswipe/Non-Sideswipe: "71.8° <= Γ <= 80.7°", "0.0° <= Γ <= 40.9°",
    # "81.6% <= mu <= 90.0%", "96.6% <= mu <= 100%"
    assert (side["gamma"]["min_deg"], side["gamma"]["max_deg"]) == pytest.approx((71.8, 80.7), abs=1e-9)
    assert (non["gamma"]["min_deg"], non["gamma"]["max_deg"]) == pytest.approx((0.0, 40.9), abs=1e-9)
    assert (side["mu_frac"]["min"], side["mu_frac"]["max"]) == pytest.approx((0.816, 0.900), abs=1e-9)
    assert (non["mu_frac"]["min"], non["mu_frac"]["max"]) == pytest.approx((0.966, 1.0), abs=1e-9)


def test_vehicle_non_sideswipe_carries_warning(fitted, shipped):
    for source in (fitted, shipped):
        assert "3 tests" in source["groups"]["vehicle_non_sideswipe"]["warning"]
        assert all("warning" not in source["groups"][g] for g in priors.GROUPS[:3])
    assert "WARNING: vehicle_non_sideswipe" in REPO_FILE.read_text("utf-8")


def test_pair_disagreement_refused(barrier, vehicle):
    broken = vehicle.copy()
    broken.loc[(broken.test_id == "CF11017") & (broken.vehicle_label == "b"), "e"] = 0.5
    with pytest.raises(RecordError, match="CF11017.*'e'"):
        priors.fit_group_priors(barrier, broken)


def test_group_density_params_are_plain_floats(shipped):
    params = priors.group_density_params(shipped, "barrier_sideswipe")
    assert set(params) == {"e", "mu_frac", "gamma"}
    assert all(type(v) is float for pair in params.values() for v in pair)
    g = shipped["groups"]["barrier_sideswipe"]
    assert params["e"] == (g["e"]["a"], g["e"]["b"])
    assert params["gamma"] == pytest.approx((math.radians(74.4333333), math.radians(1.6433441)), rel=1e-6)
    with pytest.raises(RecordError, match="unknown"):
        priors.group_density_params(shipped, "pole_sideswipe")


def test_gamma_frame_stated():
    statement = "a case maps it as Γ_global = heading_1 + sign(phi_1) * Γ_test"
    for doc in (priors.__doc__, priors.fit_group_priors.__doc__):
        assert statement in " ".join(doc.split())
    assert "Gamma_global = heading_1 + sign(phi_1) * Gamma_test" in priors.GAMMA_FRAME


# --------------------------------------------------------------------------
# the shipped files


def test_shipped_file_is_a_fresh_regeneration(tmp_path, barrier, vehicle):
    on_disk = yaml.safe_load(REPO_FILE.read_text("utf-8"))
    fresh = priors.write_prior_file(
        priors.fit_group_priors(barrier, vehicle),
        tmp_path / FILE,
        version=on_disk["prior_version"],
        created=on_disk["created"],
        package_version=on_disk["package_version"],  # a version bump must not rewrite v1
    )
    assert fresh.read_bytes() == REPO_FILE.read_bytes()
    assert on_disk["database_sha256"] == database.database_hash()


def test_regeneration_is_deterministic(tmp_path):
    first = priors.regenerate(folders=[tmp_path / "a"])[0].read_bytes()
    second = priors.regenerate(folders=[tmp_path / "a", tmp_path / "b"])
    assert all(path.read_bytes() == first for path in second)
    assert f"created: '{priors.DEFAULT_CREATED}'" in first.decode()


def test_regeneration_refuses_to_change_a_published_version(tmp_path):
    target = tmp_path / FILE
    target.write_text("# hand-edited\n", encoding="utf-8")
    with pytest.raises(RecordError, match="new version"):
        priors.regenerate(folders=[tmp_path])
    assert target.read_text("utf-8") == "# hand-edited\n"
    priors.regenerate(folders=[tmp_path], overwrite=True)
    assert target.read_bytes() == REPO_FILE.read_bytes()


def test_package_copy_equals_repo_copy():
    assert PACKAGE_FILE.read_bytes() == REPO_FILE.read_bytes()


def test_file_header_carries_provenance():
    text = REPO_FILE.read_text("utf-8")
    header = text[: text.index("\nprior_version:")]
    assert all(line.startswith("#") or not line for line in header.splitlines())
    for needle in (
        "Appendix 2, Part 1",
        "Part 2",
        "method of moments",
        "CF11006 excluded",
        "3-sigma",
        "Gamma_global = heading_1 + sign(phi_1) * Gamma_test",
        "Created: 2026-12-13",
        database.database_hash(),
        "CF10013",
    ):
        assert needle in header, needle


# --------------------------------------------------------------------------
# loading


def test_load_default_is_latest(shipped):
    assert 1 in priors.available_versions()
    latest = priors.load_priors()
    assert latest["prior_version"] == max(priors.available_versions())
    assert shipped["name"] == "iihs-appendix2-v1" and set(shipped["groups"]) == set(priors.GROUPS)
    assert priors.load_priors(REPO_FILE) == shipped


def test_load_falls_back_to_package_copy(monkeypatch, tmp_path, shipped):
    monkeypatch.setattr(priors, "REPO_PRIORS_DIR", tmp_path / "no-such-folder")
    # iihs-appendix2-v1, iihs-hierarchical-v2 and -v3: one sequence
    assert priors.available_versions() == [1, 2, 3]
    assert priors.load_priors(version=1) == shipped
    assert priors.load_priors()["name"] == "iihs-hierarchical-v3"


def test_load_unknown_version_or_mismatch(tmp_path):
    with pytest.raises(RecordError, match="not shipped"):
        priors.load_priors(version=999)
    with pytest.raises(RecordError, match="prior_version is 1, expected 2"):
        priors.load_priors(REPO_FILE, version=2)


def _broken_copy(tmp_path, edit):
    document = yaml.safe_load(REPO_FILE.read_text("utf-8"))
    edit(document)
    path = tmp_path / "broken.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    "edit, key",
    [
        (lambda d: d["groups"]["barrier_sideswipe"]["e"].pop("a"), r"groups\.barrier_sideswipe\.e\.a: expected required key"),
        (lambda d: d["groups"]["vehicle_sideswipe"]["mu_frac"].update(a=-1), r"groups\.vehicle_sideswipe\.mu_frac\.a: expected > 0"),
        (lambda d: d["groups"]["barrier_non_sideswipe"]["gamma"].update(sd_deg=0), r"groups\.barrier_non_sideswipe\.gamma\.sd_deg: expected > 0"),
        (lambda d: d.pop("database_sha256"), r"database_sha256: expected required key"),
        (lambda d: d["groups"].pop("vehicle_non_sideswipe"), r"groups\.vehicle_non_sideswipe: expected required group"),
        (lambda d: d.update(prior_verison=2), r"prior_verison: expected no such key"),
        (lambda d: d["groups"]["barrier_sideswipe"]["e"].update(distribution="normal"), r"e\.distribution: expected 'beta'"),
        (lambda d: d["groups"]["barrier_sideswipe"].update(n=23), r"barrier_sideswipe\.tests: expected 23 test IDs"),
    ],
)
def test_bad_file_names_file_and_key(tmp_path, edit, key):
    path = _broken_copy(tmp_path, edit)
    with pytest.raises(RecordError) as info:
        priors.load_priors(path)
    message = str(info.value)
    assert str(path) in message
    assert __import__("re").search(key, message), message


def test_not_yaml_or_missing(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("groups: [unclosed\n", encoding="utf-8")
    with pytest.raises(RecordError, match="bad.yaml: not valid YAML"):
        priors.load_priors(bad)
    with pytest.raises(RecordError, match="nope.yaml: cannot read"):
        priors.load_priors(tmp_path / "nope.yaml")


def test_loading_is_cheap():
    code = (
        "import sys; from bayes_sideswipe import priors; priors.load_priors(); "
        "print(sorted(m for m in ('jax', 'numpyro', 'pandas') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# --------------------------------------------------------------------------
# atomic writing


def test_write_is_atomic(tmp_path, monkeypatch, fitted):
    target = tmp_path / FILE
    target.write_bytes(b"old contents\n")

    def half_then_fail(data, stream, **kwargs):
        stream.write("prior_version: 1\ngroups:\n")  # a partial file on disk ...
        raise OSError("disk full")  # ... then the failure

    monkeypatch.setattr(priors.yaml, "dump", half_then_fail)
    with pytest.raises(OSError, match="disk full"):
        priors.write_prior_file(fitted, target, version=1, created="2026-12-13")
    assert target.read_bytes() == b"old contents\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == [FILE]  # no temp file left


def test_write_creates_readable_file(tmp_path, fitted, shipped):
    path = priors.write_prior_file(fitted, tmp_path / "new.yaml", version=1, created="2026-12-13")
    assert priors.load_priors(path) == shipped
    assert path.stat().st_mode & 0o777 == 0o644
