"""Group priors for e, μ/μ0 and Γ fitted to the IIHS tests of Appendix 2.

Source: Brach, Brach & Pongetti, "Analysis of High-Speed Sideswipe Collisions
Using Data from Small Overlap Tests" (SAE): Appendix 2, Part 1 (41
vehicle-to-barrier tests) and Part 2 (9 vehicle-to-vehicle tests), grouped as
the paper groups them ("Data Analysis", "Sideswipe/Non-Sideswipe"). Four
groups, each with independent marginals:

=========================  =====================================  ==========
group                      tests                                  n
=========================  =====================================  ==========
``barrier_sideswipe``      Part 1, upright rows (CF11006 out)     24
``barrier_non_sideswipe``  Part 1, italic rows                    16
``vehicle_sideswipe``      Part 2, upright rows, one per pair     6
``vehicle_non_sideswipe``  Part 2, italic rows, one per pair      3
=========================  =====================================  ==========

Fit
---
* ``e`` and ``mu_frac`` (μ/μ0 as a fraction): Beta by the **method of
  moments** (mean and sample variance, ddof = 1, matched exactly). Maximum
  likelihood is impossible: many values sit exactly at 0 (e) or 1 (μ/μ0),
  where a Beta log-density is -inf or +inf.
* ``gamma`` (Γ): Normal (mean, sample sd with ddof = 1), stored in degrees.
* sd uses ddof = 1 because the paper's "STD DEV" rows do (Part 1 sideswipe
  e: 0.121, reproduced here). The paper's Part 2 summary rows count each
  vehicle of a pair, i.e. every test twice; here each test counts **once**
  (vehicles a and b share e, μ/μ0 and Γ), so the vehicle-group sds are larger
  than the printed ones (e.g. non-sideswipe Γ: 21.7° here, 19.4° printed).
* CF11006 is excluded by default: the paper's 3σ rule (Data Analysis,
  "Test Outlier": e = 0.555 is more than three standard deviations from the
  mean of all 41 tests, 0.135 ± 0.130). The exclusion is written into the
  file (``outlier_rule``, ``excluded_tests``).

Γ frame
-------
The paper fits Γ in each test's own frame. Γ_test is the angle from the
(striking) vehicle's heading to the contact normal, measured toward the
engaged side; a case maps it as Γ_global = heading_1 + sign(phi_1) * Γ_test.
This matches :mod:`bayes_sideswipe.pim`, where Γ is the angle from the global
x axis to the normal pointing from body 1 into body 2: for the IIHS barrier
tests heading = 0 and phi > 0, so Γ_global = Γ_test.

.. warning::
   ``vehicle_non_sideswipe`` rests on **three tests** whose Γ spans 0–41°
   (CF10012 and CF10013 are 15° oblique, headings not collinear; only
   CF11011 is collinear). It is fitted so that the file is complete, but its
   Γ Normal (24.6° ± 21.7°) is a description of three very different
   geometries, not a population; its μ/μ0 Beta is fitted to 0.966, 1, 1. Do
   not use it without a sensitivity check.

Prior files
-----------
:func:`write_prior_file` writes a commented YAML file
(``iihs-appendix2-v{N}.yaml``); versions are never overwritten in place: a
new fit is a new ``N``. :func:`load_priors` reads and validates one (latest by
default) from the repository's ``priors/`` folder, or, for a non-editable
install, from the identical copy in ``bayes_sideswipe/data/priors/``.
:func:`group_density_params` turns a group into the plain floats the numpyro
model takes. Regenerate the shipped file with::

    python -m bayes_sideswipe.priors write

This module imports neither JAX nor numpyro, and pandas/numpy only when
fitting, so loading a prior file stays cheap.
"""

import math
import re
import tempfile
import textwrap
from importlib import resources
from pathlib import Path

import yaml

from ._io import write_atomic
from .errors import RecordError

MU_NS_LOW = 0.97
"""Lower end of a non-sideswipe test's ``mu/mu0``: the paper's 97 % rule (Data
Analysis). Six of Appendix 2's 16 non-sideswipe barrier tests were fitted at
97.4-99.3 %, the rest at 100 %."""


def mu_ns_b_from_mean(mean):
    """``b`` of Beta(1, b) for ``u = (1 - mu/mu0) / (1 - MU_NS_LOW)`` with the group's mean ``mu/mu0``.

    One parameter by the method of moments (``E u = 1 / (1 + b)``); ``a = 1``
    keeps the density finite at ``mu = mu0``, so the sampler sees no
    singularity there (a Beta with ``b < 1`` in ``mu/mu0`` itself has one).
    """
    u = min(max((1.0 - float(mean)) / (1.0 - MU_NS_LOW), 0.05), 0.9)
    return 1.0 / u - 1.0


def near_one_moments(b):
    """Mean and variance of ``1 - (1 - MU_NS_LOW) u``, ``u ~ Beta(1, b)`` (plain arithmetic: NumPy or JAX)."""
    width = 1.0 - MU_NS_LOW
    return 1.0 - width / (1.0 + b), width**2 * b / ((1.0 + b) ** 2 * (2.0 + b))

GROUPS = ("barrier_sideswipe", "barrier_non_sideswipe", "vehicle_sideswipe", "vehicle_non_sideswipe")
"""The four groups, in the order they are written."""

PRIOR_NAME = "iihs-appendix2"
"""Stem of the method-of-moments prior files: ``iihs-appendix2-v{N}.yaml``."""

PRIOR_FAMILIES = (PRIOR_NAME, "iihs-hierarchical")
"""Stems of all prior files. One version sequence runs across them: v1 is
``iihs-appendix2-v1``, v2 ``iihs-hierarchical-v2`` (Beta e population), v3
``iihs-hierarchical-v3`` (censored e population), an update writes v4..."""

DEFAULT_CREATED = "2026-12-13"
"""Fixed ``created`` date of v1, so that regeneration is byte-identical."""

REPO_PRIORS_DIR = Path(__file__).resolve().parents[2] / "priors"
"""``priors/`` at the repository root (exists for a source checkout / editable install)."""

PACKAGE_PRIORS = ("data", "priors")
"""The copy shipped inside the package, for non-editable installs."""

SOURCE = (
    "Brach, Brach & Pongetti, 'Analysis of High-Speed Sideswipe Collisions Using Data from "
    "Small Overlap Tests' (SAE), Appendix 2 Part 1 (vehicle-to-barrier) and Part 2 "
    "(vehicle-to-vehicle)"
)

FIT_METHOD = (
    "e, mu_frac: Beta by the method of moments (sample mean and variance, ddof=1; MLE is "
    "impossible with values exactly at 0 or 1); gamma: Normal(sample mean, sample sd ddof=1); "
    "independent marginals; one value per test (vehicle-to-vehicle pairs a/b counted once)"
)

GAMMA_FRAME = (
    "Gamma_test is the angle from the (striking) vehicle's heading to the contact normal, "
    "measured toward the engaged side; a case maps it as "
    "Gamma_global = heading_1 + sign(phi_1) * Gamma_test"
)

OUTLIER_RULE = (
    "CF11006 excluded: e = 0.555 is more than 3 sd from the mean of all 41 barrier tests "
    "(0.135 +/- 0.130; Data Analysis, 'Test Outlier')"
)

NO_OUTLIER_RULE = "none: all tests kept (exclude_outliers=False)"

VEHICLE_NON_SIDESWIPE_WARNING = (
    "only 3 tests, Gamma 0-41 deg: CF10012 and CF10013 are 15 deg oblique (headings not "
    "collinear), CF11011 collinear; the Gamma Normal describes three different geometries, "
    "not a population. Use only with a sensitivity check."
)

_FILE_RE = re.compile(rf"^(?P<family>{'|'.join(map(re.escape, PRIOR_FAMILIES))})-v(?P<version>[1-9][0-9]*)\.yaml$")
_SIG_DIGITS = 10  # rounding of stored floats: removes unit-conversion noise (0.959 not 0.9590000000000001)

_TOP_KEYS = {
    "prior_version": int,
    "name": str,
    "created": str,
    "package_version": str,
    "database_sha256": str,
    "source": str,
    "fit_method": str,
    "gamma_frame": str,
    "outlier_rule": str,
    "excluded_tests": list,
    "groups": dict,
}
_GROUP_KEYS = {"n", "tests", "e", "mu_frac", "gamma"}
_GROUP_OPTIONAL = {"warning", "influence"}
# Optional provenance written by ``priors update`` (bayes_sideswipe.prior_update); v1 and v2 have none.
_TOP_OPTIONAL = {
    "previous_version": int,
    "added_tests": list,
    "settings": dict,
    "diagnostics": dict,
    "discrepancy": dict,  # model discrepancy (bayes_sideswipe.discrepancy), read by inference.discrepancy_of
}
_INFLUENCE_KEYS = ("test", "e_mean_shift", "mu_frac_mean_shift", "pareto_k")
_BETA_KEYS = ("a", "b", "mean", "sd", "min", "max")
_NORMAL_KEYS = ("mean_deg", "sd_deg", "min_deg", "max_deg")


# --------------------------------------------------------------------------
# fitting


def fit_group_priors(barrier_df, vehicle_df, *, exclude_outliers=True):
    """Fit Beta(e), Beta(μ/μ0) and Normal(Γ) for each of the four groups.

    **Arguments:**

    - ``barrier_df``: Appendix 2 Part 1 as from
      :func:`bayes_sideswipe.database.load_barrier_tests` (SI: ``gamma`` in rad,
      ``mu_frac`` a fraction), one row per test.
    - ``vehicle_df``: Part 2 as from
      :func:`~bayes_sideswipe.database.load_vehicle_tests`, one row per vehicle;
      the two rows of a test must share ``e``, ``mu_frac`` and ``gamma`` and are
      used **once**.

    **Other arguments:**

    - ``exclude_outliers``: drop rows with ``outlier`` True (CF11006, the
      paper's 3σ rule). Recorded in ``outlier_rule``/``excluded_tests``.

    **Returns** a dict ``{"fit_method", "outlier_rule", "excluded_tests",
    "groups": {group: {n, tests, e, mu_frac, gamma[, warning]}}}`` with the
    layout of a prior file (see :func:`write_prior_file`). Γ is in degrees
    (``mean_deg``...). Each distribution keeps the sample mean, sd, min and
    max; ``n`` and ``tests`` (paper order) are those of the group.

    Γ frame: Γ_test is the angle from the (striking) vehicle's heading to the
    contact normal, measured toward the engaged side; a case maps it as
    Γ_global = heading_1 + sign(phi_1) * Γ_test.
    """
    excluded = []
    tables = {}
    for config, df in (("barrier", barrier_df), ("vehicle", vehicle_df)):
        per_test = _one_row_per_test(df, config)
        if exclude_outliers:
            flagged = per_test["outlier"].fillna(False).astype(bool)
            excluded += list(per_test.loc[flagged, "test_id"])
            per_test = per_test.loc[~flagged]
        tables[config] = per_test

    groups = {}
    for name in GROUPS:
        config, kind = name.split("_", 1)
        rows = tables[config][tables[config]["group"] == kind]
        if len(rows) < 2:
            raise RecordError(f"prior group {name}: {len(rows)} test(s); at least 2 are needed for a variance")
        group = {
            "n": len(rows),
            "tests": [str(t) for t in rows["test_id"]],
            "e": _beta_moments(rows["e"], f"{name}.e"),
            "mu_frac": _beta_moments(rows["mu_frac"], f"{name}.mu_frac"),
            "gamma": _normal_deg(rows["gamma"], f"{name}.gamma"),
        }
        if name == "vehicle_non_sideswipe":
            # LOUD: three tests, two of them oblique (15°), Γ from 0° to 40.9°.
            # Fitted only so that every group exists; see the module warning.
            group["warning"] = VEHICLE_NON_SIDESWIPE_WARNING
        groups[name] = group

    return {
        "fit_method": FIT_METHOD,
        "outlier_rule": OUTLIER_RULE if excluded else NO_OUTLIER_RULE,
        "excluded_tests": excluded,
        "groups": groups,
    }


def _one_row_per_test(df, config):
    """Rows of one configuration, one per test_id; pairs must agree on e, mu_frac, gamma."""
    rows = df[df["configuration"] == config] if "configuration" in df else df
    for test_id, pair in rows.groupby("test_id", sort=False):
        for column in ("e", "mu_frac", "gamma", "group"):
            if pair[column].nunique(dropna=False) > 1:
                raise RecordError(
                    f"{config} test {test_id}: vehicles disagree on {column!r} "
                    f"({', '.join(map(str, pair[column]))}); a test has one value"
                )
    return rows.drop_duplicates("test_id", keep="first")


def _stats(values):
    import numpy as np

    x = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(x)):
        return None
    return float(x.mean()), float(x.std(ddof=1)), float(x.min()), float(x.max())


def _beta_moments(values, where):
    """Beta(a, b) with the sample mean and variance (ddof=1): the method of moments."""
    result = _stats(values)
    if result is None:
        raise RecordError(f"prior {where}: missing or non-finite values")
    mean, sd, lo, hi = result
    var = sd**2
    if not (0.0 <= lo and hi <= 1.0 and 0.0 < var < mean * (1.0 - mean)):
        raise RecordError(
            f"prior {where}: no Beta has mean {mean:.4g} and variance {var:.4g} "
            "(need values in [0, 1] and 0 < var < mean(1 - mean))"
        )
    common = mean * (1.0 - mean) / var - 1.0
    return {
        "distribution": "beta",
        "a": _r(mean * common),
        "b": _r((1.0 - mean) * common),
        "mean": _r(mean),
        "sd": _r(sd),
        "min": _r(lo),
        "max": _r(hi),
    }


def _normal_deg(values_rad, where):
    result = _stats(values_rad)
    if result is None:
        raise RecordError(f"prior {where}: missing or non-finite values")
    mean, sd, lo, hi = map(math.degrees, result)
    if not sd > 0:
        raise RecordError(f"prior {where}: all values equal; a Normal needs sd > 0")
    return {"distribution": "normal", "mean_deg": _r(mean), "sd_deg": _r(sd), "min_deg": _r(lo), "max_deg": _r(hi)}


def _r(value):
    return float(f"{value:.{_SIG_DIGITS}g}")


# --------------------------------------------------------------------------
# writing


class _Dumper(yaml.SafeDumper):
    """Block mappings, but short lists of scalars (test IDs) on one line."""


def _represent_list(dumper, data):
    flow = all(isinstance(item, (str, int, float)) for item in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(list, _represent_list)


def prior_document(priors, *, version, created, package_version=None, database_sha256=None):
    """The full prior-file mapping: provenance keys plus the fitted ``priors``.

    ``package_version`` defaults to the running package's; ``database_sha256``
    to :func:`bayes_sideswipe.database.database_hash` (the shipped CSVs; pass
    your own when ``priors`` were fitted to other tables).
    """
    if package_version is None:
        from . import __version__ as package_version
    if database_sha256 is None:
        from .database import database_hash

        database_sha256 = database_hash()
    if not (isinstance(version, int) and not isinstance(version, bool) and version >= 1):
        raise RecordError(f"prior version must be an integer >= 1, got {version!r}")
    document = {
        "prior_version": version,
        "name": f"{PRIOR_NAME}-v{version}",
        "created": str(created),
        "package_version": str(package_version),
        "database_sha256": str(database_sha256),
        "source": SOURCE,
        "fit_method": priors["fit_method"],
        "gamma_frame": GAMMA_FRAME,
        "outlier_rule": priors["outlier_rule"],
        "excluded_tests": list(priors["excluded_tests"]),
        "groups": {name: priors["groups"][name] for name in GROUPS},
    }
    _validate(document, "<prior document>")
    return document


def _header(document):
    excluded = ", ".join(document["excluded_tests"]) or "none"
    lines = [
        f"{document['name']}: priors for e, mu/mu0 and Gamma by collision group",
        "",
        "What: independent marginal priors for the restitution coefficient e, the",
        "  impulse ratio mu_frac = mu/mu0 (a fraction, not %) and the contact-surface",
        "  angle Gamma (degrees), for four groups of small-overlap collisions.",
        "Source: Brach, Brach & Pongetti, 'Analysis of High-Speed Sideswipe Collisions",
        "  Using Data from Small Overlap Tests' (SAE); values from Appendix 2, Part 1",
        "  (41 vehicle-to-barrier tests) and Part 2 (9 vehicle-to-vehicle tests), as",
        "  shipped in bayes_sideswipe/data/iihs_*.csv (see data/PROVENANCE.md).",
        "Fit: e and mu_frac Beta(a, b) by the method of moments (sample mean and",
        "  variance, ddof=1): MLE is impossible, many values are exactly 0 or 1.",
        "  Gamma Normal(mean, sd ddof=1). One value per test: vehicle pairs a/b share",
        "  e, mu_frac and Gamma and count once (the paper's Part 2 summary rows count",
        "  them twice, so its printed sds are smaller).",
        f"Outlier rule: {excluded} excluded -- the paper's 3-sigma rule (Data Analysis,",
        "  'Test Outlier': e = 0.555 vs mean 0.135, sd 0.130 of all 41 barrier tests).",
        "Gamma frame: Gamma_test is the angle from the (striking) vehicle's heading to",
        "  the contact normal, measured toward the engaged side; a case maps it as",
        "  Gamma_global = heading_1 + sign(phi_1) * Gamma_test (bayes_sideswipe.pim:",
        "  from the global x axis to the normal from body 1 into body 2; IIHS barrier",
        "  tests have heading 0 and phi > 0, so there Gamma_global = Gamma_test).",
        f"Created: {document['created']}    package version: {document['package_version']}",
        "Database sha256 (bayes_sideswipe.database.database_hash()):",
        f"  {document['database_sha256']}",
        "Tests per group (paper order):",
    ]
    for name, group in document["groups"].items():
        lines += textwrap.wrap(
            f"{name} (n={group['n']}): {', '.join(group['tests'])}",
            width=76, initial_indent="  ", subsequent_indent="      ", break_on_hyphens=False,
        )
    lines += [
        "",
        "!! WARNING: vehicle_non_sideswipe has only 3 tests and Gamma 0-41 deg (two",
        "!! of them 15 deg oblique). It is fitted so the file is complete; do not",
        "!! trust its Gamma (or mu_frac) prior without a sensitivity check.",
        "",
        "Regenerate: python -m bayes_sideswipe.priors write   (never edit by hand;",
        "a new fit is a new version file, old versions are kept).",
    ]
    return "".join(f"# {line}".rstrip() + "\n" for line in lines) + "\n"


def write_prior_file(priors, path, *, version, created, package_version=None, database_sha256=None):
    """Write ``priors`` (from :func:`fit_group_priors`) as a commented YAML prior file.

    The file is written atomically: to a temporary file in the same folder,
    then moved over ``path`` with :func:`os.replace`; on any error the old file
    is untouched and the temporary one removed. Output is deterministic: the
    same inputs give the same bytes. See :func:`prior_document` for the
    provenance keys. Returns the path.
    """
    path = Path(path)
    document = prior_document(
        priors, version=version, created=created, package_version=package_version, database_sha256=database_sha256
    )
    def write(stream):
        stream.write(_header(document))
        yaml.dump(document, stream, Dumper=_Dumper, sort_keys=False, allow_unicode=False, width=100)

    return write_atomic(path, write)


# --------------------------------------------------------------------------
# reading


def _package_dir():
    return resources.files("bayes_sideswipe").joinpath(*PACKAGE_PRIORS)


def versions_in(folder):
    """{version: file} of the prior files (every family) in ``folder``; one version, one file."""
    folder = Path(folder) if isinstance(folder, str) else folder
    try:
        names = sorted(entry.name for entry in folder.iterdir())
    except (FileNotFoundError, NotADirectoryError):
        return {}
    found = {}
    for name in names:
        match = _FILE_RE.match(name)
        if match:
            version = int(match["version"])
            if version in found:
                raise RecordError(f"{folder}: two prior files claim version {version}: {found[version].name} and "
                                  f"{name}; versions run in one sequence across {', '.join(PRIOR_FAMILIES)}")
            found[version] = folder.joinpath(name)
    return found


def _shipped(priors_dir=None):
    """{version: file} from ``priors_dir``, else the repo's priors/ if it has any, else the package copy."""
    if priors_dir is not None:
        return versions_in(Path(priors_dir))
    # parents[2] is the repository only for a checkout / editable install; for a
    # wheel it is lib/pythonX.Y, so ask for the repo's pyproject.toml as well.
    in_repo = REPO_PRIORS_DIR.parent.joinpath("pyproject.toml").is_file()
    return (versions_in(REPO_PRIORS_DIR) if in_repo else {}) or versions_in(_package_dir())


def available_versions(priors_dir=None):
    """Sorted prior versions shipped (``priors_dir``, else repo ``priors/``, else the package copy)."""
    return sorted(_shipped(priors_dir))


def version_path(version, priors_dir=None):
    """The file of prior ``version``; an unknown version is an error listing the available ones."""
    shipped = _shipped(priors_dir)
    where = priors_dir or f"{REPO_PRIORS_DIR} or the package's data/priors/"
    if not shipped:
        raise RecordError(f"no prior files found in {where}")
    if version not in shipped:
        listed = ", ".join(f"v{v} ({p.name})" for v, p in sorted(shipped.items()))
        raise RecordError(f"prior version {version!r} is not shipped in {where}; available: {listed}")
    return shipped[version]


def load_priors(path=None, version=None, *, priors_dir=None):
    """Read and validate a prior file; returns its mapping (see :func:`write_prior_file`).

    - ``path`` given: that file (if ``version`` is given too, the file's
      ``prior_version`` must equal it).
    - else ``version`` given: the file of that version, of either family
      (``iihs-appendix2-v{N}.yaml`` or ``iihs-hierarchical-v{N}.yaml``; one
      version sequence across both).
    - else: the latest version. Adding a version therefore changes what an
      unpinned case uses; the shipped cases pin theirs (``collision.priors.version``).

    "Shipped" means ``priors_dir`` if given, else the repository's ``priors/``
    folder (source checkout or editable install, found as
    ``Path(__file__).parents[2] / "priors"``) or, if it is absent, the
    identical copy in ``bayes_sideswipe/data/priors/``. Errors are
    :class:`~bayes_sideswipe.errors.RecordError` naming the file and the key path.
    """
    if path is None:
        if version is None:
            shipped = _shipped(priors_dir)
            if not shipped:
                raise RecordError(f"no prior files found in {priors_dir or REPO_PRIORS_DIR} "
                                  "or in the package's data/priors/")
            version = max(shipped)
        source = version_path(version, priors_dir)
    else:
        source = Path(path)
    label = str(source)
    try:
        text = source.read_text(encoding="utf-8")
    except OSError as error:
        raise RecordError(f"{label}: cannot read prior file ({error})") from error
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise RecordError(f"{label}: not valid YAML ({error})") from error
    _validate(document, label)
    if version is not None and document["prior_version"] != version:
        raise RecordError(f"{label}: prior_version is {document['prior_version']}, expected {version}")
    return document


def _validate(document, label):
    """Schema (keys, types) then meaning (a, b, sd > 0; n matches tests); all problems at once."""
    problems = []

    def bad(key, expected):
        problems.append(f"{key}: expected {expected}")

    if not isinstance(document, dict):
        raise RecordError(f"{label}: expected a YAML mapping at the top level")
    for key in sorted(set(document) - set(_TOP_KEYS) - set(_TOP_OPTIONAL)):
        bad(key, f"no such key (known: {', '.join([*_TOP_KEYS, *_TOP_OPTIONAL])})")
    for key, kind in _TOP_OPTIONAL.items():
        if key in document and (not isinstance(document[key], kind) or isinstance(document[key], bool)):
            bad(key, f"a {kind.__name__}, got {type(document[key]).__name__}")
    if isinstance(document.get("previous_version"), int) and isinstance(document.get("prior_version"), int) \
            and not 1 <= document["previous_version"] < document["prior_version"]:
        bad("previous_version", f"an integer in [1, prior_version), got {document['previous_version']}")
    if isinstance(document.get("added_tests"), list) and not all(isinstance(t, str) for t in document["added_tests"]):
        bad("added_tests", "a list of test IDs")
    for key, kind in _TOP_KEYS.items():
        if key not in document:
            bad(key, f"required key, missing ({kind.__name__})")
        elif not isinstance(document[key], kind) or isinstance(document[key], bool):
            bad(key, f"a {kind.__name__}, got {type(document[key]).__name__}")
    version = document.get("prior_version")
    if isinstance(version, int) and version < 1:
        bad("prior_version", f"an integer >= 1, got {version}")
    groups = document.get("groups")
    if isinstance(groups, dict):
        for name in sorted(set(groups) - set(GROUPS)):
            bad(f"groups.{name}", f"one of {', '.join(GROUPS)}")
        for name in GROUPS:
            if name not in groups:
                bad(f"groups.{name}", "required group, missing")
            else:
                _validate_group(groups[name], f"groups.{name}", bad)
    if problems:
        raise RecordError(f"{label}: invalid prior file:\n  " + "\n  ".join(problems))


def _validate_group(group, where, bad):
    if not isinstance(group, dict):
        return bad(where, "a mapping")
    for key in sorted(set(group) - _GROUP_KEYS - _GROUP_OPTIONAL):
        bad(f"{where}.{key}", f"no such key (known: {', '.join(sorted(_GROUP_KEYS | _GROUP_OPTIONAL))})")
    for key in sorted(_GROUP_KEYS - set(group)):
        bad(f"{where}.{key}", "required key, missing")
    n, tests = group.get("n"), group.get("tests")
    if "n" in group and not (_is_int(n) and n >= 2):
        bad(f"{where}.n", f"an integer >= 2, got {n!r}")
    if "tests" in group:
        if not (isinstance(tests, list) and all(isinstance(t, str) for t in tests)):
            bad(f"{where}.tests", "a list of test IDs")
        elif len(set(tests)) != len(tests):
            bad(f"{where}.tests", "unique test IDs")
        elif _is_int(n) and len(tests) != n:
            bad(f"{where}.tests", f"{n} test IDs (= n), got {len(tests)}")
    if "warning" in group and not isinstance(group["warning"], str):
        bad(f"{where}.warning", "a string")
    if "influence" in group:
        _validate_influence(group["influence"], f"{where}.influence", tests if isinstance(tests, list) else None, bad)
    for quantity in ("e", "mu_frac"):
        if quantity in group:
            _validate_dist(group[quantity], f"{where}.{quantity}", "beta", _BETA_KEYS, ("a", "b", "sd"), bad)
    if "gamma" in group:
        _validate_dist(group["gamma"], f"{where}.gamma", "normal", _NORMAL_KEYS, ("sd_deg",), bad)


def _validate_influence(rows, where, tests, bad):
    """Per-test influence: a list of {test, e_mean_shift, mu_frac_mean_shift, pareto_k}, tests of the group."""
    if not isinstance(rows, list):
        return bad(where, "a list of {" + ", ".join(_INFLUENCE_KEYS) + "}")
    for i, row in enumerate(rows):
        at = f"{where}[{i}]"
        if not isinstance(row, dict) or set(row) != set(_INFLUENCE_KEYS):
            bad(at, "a mapping with exactly the keys " + ", ".join(_INFLUENCE_KEYS))
            continue
        if not isinstance(row["test"], str) or (tests is not None and row["test"] not in tests):
            bad(f"{at}.test", f"a test ID of the group, got {row['test']!r}")
        for key in _INFLUENCE_KEYS[1:]:
            if not _is_number(row[key]):
                bad(f"{at}.{key}", f"a finite number, got {row[key]!r}")


def _validate_dist(dist, where, family, keys, positive, bad):
    if not isinstance(dist, dict):
        return bad(where, "a mapping")
    known = ("distribution", *keys)
    for key in sorted(set(dist) - set(known)):
        bad(f"{where}.{key}", f"no such key (known: {', '.join(known)})")
    if dist.get("distribution") != family:
        bad(f"{where}.distribution", f"{family!r}, got {dist.get('distribution')!r}")
    for key in keys:
        value = dist.get(key)
        if key not in dist:
            bad(f"{where}.{key}", "required key, missing")
        elif not _is_number(value):
            bad(f"{where}.{key}", f"a finite number, got {value!r}")
        elif key in positive and not value > 0:
            bad(f"{where}.{key}", f"> 0, got {value!r}")
    if family == "beta":
        values = [dist.get(k) for k in ("min", "mean", "max")]
        if all(_is_number(v) for v in values) and not 0 <= values[0] <= values[1] <= values[2] <= 1:
            bad(f"{where}", f"0 <= min <= mean <= max <= 1, got {values}")


def _is_int(value):
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


# --------------------------------------------------------------------------
# for the model


def group_density_params(priors, group):
    """Plain floats for one group: ``{"e": (a, b), "mu_frac": (a, b), "gamma": (mean_rad, sd_rad)}``.

    ``priors`` is a loaded prior file (:func:`load_priors`) or the output of
    :func:`fit_group_priors`. Γ is converted to radians, in the test frame
    (see the module docstring for the map to a case's global frame).
    """
    groups = priors["groups"]
    if group not in groups:
        raise RecordError(f"prior group {group!r} unknown; known: {', '.join(groups)}")
    g = groups[group]
    return {
        "e": (float(g["e"]["a"]), float(g["e"]["b"])),
        "mu_frac": (float(g["mu_frac"]["a"]), float(g["mu_frac"]["b"])),
        "gamma": (math.radians(g["gamma"]["mean_deg"]), math.radians(g["gamma"]["sd_deg"])),
    }


# --------------------------------------------------------------------------
# regeneration


def package_priors_dir():
    """Source folder of the package copy (``src/bayes_sideswipe/data/priors``)."""
    return Path(__file__).resolve().parent.joinpath(*PACKAGE_PRIORS)


def regenerate(*, version=1, created=DEFAULT_CREATED, folders=None, overwrite=False):
    """Fit the shipped database and write ``iihs-appendix2-v{version}.yaml`` to each folder.

    ``folders`` defaults to the repo ``priors/`` and the package copy. A file
    that already exists is only rewritten if the new bytes are identical (a
    no-op) or ``overwrite`` is True: a published version does not change
    silently -- a new fit gets a new version. Returns the written paths.
    """
    from .database import load_barrier_tests, load_vehicle_tests

    if folders is None:
        if not REPO_PRIORS_DIR.parent.joinpath("pyproject.toml").is_file():
            raise RecordError(f"{REPO_PRIORS_DIR.parent} is not the bayes-sideswipe repository; pass folders")
        folders = (REPO_PRIORS_DIR, package_priors_dir())
    priors = fit_group_priors(load_barrier_tests(), load_vehicle_tests())
    name = f"{PRIOR_NAME}-v{version}.yaml"
    with tempfile.TemporaryDirectory() as scratch:
        fresh = write_prior_file(priors, Path(scratch) / name, version=version, created=created).read_bytes()
    targets = [Path(folder) / name for folder in folders]
    if not overwrite:
        for target in targets:
            if target.is_file() and target.read_bytes() != fresh:
                raise RecordError(
                    f"{target}: exists and differs from a fresh fit; write a new version "
                    "(--version N+1) or pass --overwrite"
                )
    written = []
    for target in targets:
        target.parent.mkdir(parents=True, exist_ok=True)
        written.append(write_prior_file(priors, target, version=version, created=created))
    return written


def _main(argv=None):
    import argparse

    parser = argparse.ArgumentParser(prog="python -m bayes_sideswipe.priors", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    write = sub.add_parser("write", help="regenerate priors/iihs-appendix2-v{N}.yaml and the package copy")
    write.add_argument("--version", type=int, default=1, help="prior version N (default 1)")
    write.add_argument("--created", default=DEFAULT_CREATED, help=f"date written into the file (default {DEFAULT_CREATED})")
    write.add_argument("--overwrite", action="store_true", help="replace an existing file that differs")
    args = parser.parse_args(argv)
    try:
        for path in regenerate(version=args.version, created=args.created, overwrite=args.overwrite):
            print(path)
    except RecordError as error:
        parser.exit(2, f"error: {error}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
