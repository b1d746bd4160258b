"""Model criticism: reproducibility, learned populations and the ``check`` command.

Databases and fixtures: tests/check_databases.py and conftest.py.
"""

import numpy as np
import pytest
from check_databases import SEED

from bayes_sideswipe import check as C
from bayes_sideswipe import synthetic

pytestmark = pytest.mark.slow


# A short run: determinism does not depend on its length.
SHORT = {"chains": 1, "warmup": 150, "draws": 150}


def test_same_seed_same_numbers():
    records, truth = synthetic.generate(40, seed=SEED)
    settings = C.Settings(phi_prior_sd=truth["phi_prior_sd"], **SHORT)
    data, _ = C.prepare(records, settings)
    a = C.fit(data, (), settings)
    b = C.fit(data, (), settings)
    np.testing.assert_array_equal(a.samples["e"], b.samples["e"])
    assert a.elpd == b.elpd


def test_learned_populations_move_toward_the_database():
    """population="learned" (issue 11) and e_prior="learned" (session 18): on an off-model database (sideswipe
    mu/mu0 uniform on [0.6, 0.97], e uniform on [0, 0.4] and [0, 0.3], not the priors' Betas), the learned
    sideswipe mu/mu0 mean and the learned e mean move from the priors' toward the database's; "fixed" keeps the
    priors. The e site itself stays Uniform(0, 1): its population enters as a factor of its own."""
    records, truth = synthetic.generate(40, seed=SEED, nuisance="off")
    settings = C.Settings(population="learned", e_prior="learned", **SHORT)
    data, _ = C.prepare(records, settings)
    np.testing.assert_array_equal(data["e_ab"], 1.0)
    f = C.fit(data, (), settings)
    assert {"pop_logit_mean", "pop_log_conc", "mu_ns_log_b", "e_pop_logit_mean", "e_pop_log_conc"} <= set(f.samples)
    e_ab, mu_ab, b = C.population_ab(f.samples, data)
    tests = truth["tests"]
    for name, prior_ab, learned_ab, true_mean in (
            ("sideswipe mu/mu0", data["mu_ab"][0], mu_ab[0], tests[tests.group == "sideswipe"].mu_frac.mean()),
            ("e", data["e_centre"], e_ab[0], tests.e.mean())):
        prior, learned = prior_ab[0] / prior_ab.sum(), learned_ab[0] / learned_ab.sum()
        print(name, "mean: prior", prior, "learned", learned, "database", true_mean)
        assert abs(learned - true_mean) < 0.5 * abs(prior - true_mean), name
    fixed = C.population_ab({}, data)
    np.testing.assert_array_equal(fixed[1], data["mu_ab"])
    np.testing.assert_array_equal(fixed[0], data["e_ab"])


def test_check_command_end_to_end(tmp_path, capsys):
    """The command, its outputs and its exit status. A short run (2 x (150 + 150), SHORT's lengths, so its
    base fit's compiled loop is test_same_seed_same_numbers'): this test is about the command; finding,
    naming and sizing at full length are test_check.py's. Too short for the ESS gate, so the command must
    say so and exit 1; with --allow-unreliable the same run says so and exits 0."""
    from bayes_sideswipe.cli import main

    csv = tmp_path / "hidden.csv"
    assert main(["synthetic", "--out", str(csv), "--hidden", "marker_offset:dx=0.35,dy=0.25", "--seed", "7"]) == 0
    out = tmp_path / "out"
    args = ["check", "--tests", str(csv), "--effects", "tire_impulse,marker_offset",
            "--max-effects", "1", "--no-progress", "--chains", "2", "--warmup", str(SHORT["warmup"]),
            "--draws", str(SHORT["draws"])]
    code = main(args + ["--out", str(out), "--history", str(tmp_path / "h.json")])
    captured = capsys.readouterr()
    assert code == 1, captured.out
    assert "SAMPLER DIAGNOSTICS FAIL: the numbers below are not trustworthy" in captured.out
    assert "exit status 1: sampler diagnostics failed" in captured.err
    assert "CONCLUSION: marker_offset" in captured.out
    assert {p.name for p in out.iterdir()} >= {"check.json", "tests_base.csv", "tests_final.csv", "calibration.png",
                                               "residuals_vs_covariates.png", "residuals_by_channel.png",
                                               "error_history.png"}
    # --allow-unreliable: the same run (its samplers already compiled in this process), still loud, exit 0,
    # and the same numbers (same file, same seed).
    again = tmp_path / "again"
    assert main(args + ["--out", str(again), "--allow-unreliable"]) == 0
    captured = capsys.readouterr()
    assert "SAMPLER DIAGNOSTICS FAIL" in captured.out and "CONCLUSION: marker_offset" in captured.out
    for name in ("tests_base.csv", "tests_final.csv"):
        assert (again / name).read_bytes() == (out / name).read_bytes(), name
