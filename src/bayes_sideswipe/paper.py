"""The paper's worked results, reproduced from the shipped data.

* :func:`reproduce_cf11002`: Table 2 forward (the paper's fitted parameters
  give the measured velocities) and inverse (our least squares recovers them);
* :func:`appendix2_radii_of_gyration`: for each Appendix 2 barrier test, the
  radius of gyration that makes its printed parameters reproduce its Ω;
* :func:`radius_of_gyration_by_body_style`: those radii per body style, the
  default a case file gets with ``body_style`` (``data/radius-of-gyration-by-body-style.yaml``).
"""

from dataclasses import dataclass

import numpy as np

from . import identify, pim
from .database import load_barrier_tests, load_cf11002


@dataclass(frozen=True)
class Comparison:
    quantity: str
    unit: str
    measured: float
    predicted: float

    @property
    def rel_error(self):
        return self.predicted / self.measured - 1


def cf11002_test():
    """CF11002 as a :class:`identify.BarrierTest` (Table 2 inputs, SI)."""
    c = load_cf11002()
    return identify.BarrierTest(
        mass=c["mass"], inertia=c["yaw_inertia"], v0=c["v0"], overall_width=c["overall_width"],
        overlap_length=c["overlap_length"], a_p=c["front_to_a_pillar"], vx_post=c["vx_post"],
        vy_post=c["vy_post"], omega_post=c["omega_post"])


def reproduce_cf11002():
    """Forward and inverse reproduction of Table 2; returns ``(comparisons, paper, fit)``.

    ``comparisons`` puts the measured ΔVx, ΔVy, Ω and |ΔV| (Appendix 2, row
    CF11002, in the paper's sign: reductions) beside the model's, with Table
    2's fitted ``phi, e, mu/mu0``. ``paper`` holds those parameters; ``fit`` is
    our :class:`identify.Identification` from the measured velocities.
    """
    c, test = load_cf11002(), cf11002_test()
    body = pim.Body(test.mass, test.inertia, np.array([test.v0, 0.0]), 0.0, 0.0, c["d"], c["phi"])
    out = pim.impact(body, pim.Barrier(), pim.Collision(c["e"], c["gamma"], mu_frac=c["mu_frac"])).body1
    row = load_barrier_tests().set_index("test_id").loc["CF11002"]
    comparisons = [
        Comparison("ΔVx (reduction)", "m/s", row.dvx_reported, -float(out.delta_v[0])),
        Comparison("ΔVy (to the right)", "m/s", row.dvy_reported, -float(out.delta_v[1])),
        Comparison("Ω", "deg/s", np.degrees(row.omega_post), np.degrees(float(out.yaw_rate))),
        Comparison("|ΔV|", "m/s", row.dv_reported, float(out.delta_v_mag)),
    ]
    paper = {"phi": c["phi"], "e": c["e"], "mu_frac": c["mu_frac"], "d": c["d"], "gamma": c["gamma"]}
    return comparisons, paper, identify.identify_barrier_test(test)


def appendix2_radii_of_gyration(groups=("sideswipe", "non_sideswipe")):
    """For each barrier test: every ``k`` in [1.1, 1.7] m that reproduces its Ω, with the ΔV it then gives.

    Returns a list of dicts (test_id, group, roots ``[(k, dv_model)]``, dv_reported).
    """
    rows = load_barrier_tests()
    out = []
    for row in rows[rows.group.isin(groups)].itertuples():
        roots = identify.radius_of_gyration_for_yaw_rate(
            row.v0, row.d, row.phi, row.gamma, row.e, row.mu_frac, row.omega_post)
        out.append(dict(test_id=row.test_id, group=row.group, outlier=row.outlier,
                        roots=roots, dv_reported=row.dv_reported))
    return out


# Appendix 2's vehicle types -> the body_style a case file names.
BODY_STYLES = {"Sedan": "sedan", "Subcompact": "subcompact", "Cross Utility": "crossover", "Minivan": "minivan",
               "Pickup Truck": "pickup"}


def radius_of_gyration_by_body_style():
    """Default yaw radius of gyration per body style from the Appendix 2 barrier tests (a document).

    Per test, the mean of the ``k`` roots of :func:`appendix2_radii_of_gyration`
    (tests without a root in [1.1, 1.7] m are left out). Per style: the mean
    of its tests and, as sd, the predictive sd of a new vehicle of that style,
    ``s sqrt(1 + 1/n)``, where ``s`` is the within-style sd pooled over the
    styles (one style, the sedans, carries almost all of it: a style of one or
    two tests has no sd of its own). These are *effective* radii: what rigid-body
    PIM needs, with the paper's fitted d and phi, to give each test's measured
    Ω; not scale measurements.
    """
    from .database import database_hash

    types = load_barrier_tests().set_index("test_id")["vehicle_type"]
    ks = {}
    for r in appendix2_radii_of_gyration():
        if r["roots"]:
            k = float(np.mean([k for k, _ in r["roots"]]))
            ks.setdefault(BODY_STYLES[types[r["test_id"]]], []).append((r["test_id"], k))
    ss = sum(float(np.sum((np.array([k for _, k in v]) - np.mean([k for _, k in v])) ** 2)) for v in ks.values())
    dof = sum(len(v) - 1 for v in ks.values())
    pooled = float(np.sqrt(ss / dof))
    styles = {}
    for style in sorted(ks, key=lambda s: -len(ks[s])):
        k = np.array([x for _, x in ks[style]])
        styles[style] = {"radius_of_gyration_m": round(float(k.mean()), 3),
                         "sd_m": round(pooled * float(np.sqrt(1 + 1 / len(k))), 3), "n": len(k),
                         "tests": [t for t, _ in ks[style]]}
    return {
        "name": "radius-of-gyration-by-body-style-v1",
        "source": ("IIHS small-overlap barrier tests of Appendix 2 Part 1 (Brach, Brach & Pongetti): per test the "
                   "yaw radius of gyration k in [1.1, 1.7] m with which the printed d, phi, Gamma, e, mu/mu0 "
                   f"reproduce the measured yaw rate (bayes-sideswipe appendix2); database sha256 "
                   f"{database_hash()[:16]}"),
        "method": (f"mean of each style's tests; sd = s sqrt(1 + 1/n), s = {pooled:.3f} m the within-style sd "
                   "pooled over the styles (the predictive sd of a new vehicle of the style)"),
        "note": ("Effective radii for rigid-body PIM, not scale measurements. Styles with one or two tests "
                 "(crossover, minivan, pickup, subcompact) rest on those vehicles alone (a Subaru Forester, a "
                 "Honda Odyssey, two Toyota Tundras, a Fiat 500); prefer a measured or published inertia of "
                 "the make and model where one exists."),
        "styles": styles,
    }


def body_style_text():
    """The shipped body-style file's text (YAML, a header line first)."""
    import yaml

    doc = radius_of_gyration_by_body_style()
    return ("# Default yaw radius of gyration by body style (case files: vehicles[i].body_style).\n"
            "# Regenerate: bayes-sideswipe appendix2 --write-body-styles FILE (never edit by hand).\n"
            + yaml.safe_dump(doc, sort_keys=False, width=100, default_flow_style=None))


__all__ = ["Comparison", "cf11002_test", "reproduce_cf11002", "appendix2_radii_of_gyration",
           "radius_of_gyration_by_body_style", "body_style_text"]
