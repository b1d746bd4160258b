"""Reconstruction: the CF11002 case recovers the known speed; reproducibility; calibration; conflicts."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from bayes_sideswipe import inference
from bayes_sideswipe.calibration import simulate_and_reconstruct
from bayes_sideswipe.case import load_case
from bayes_sideswipe.reconstruct import reconstruct

SMALL = dict(chains=2, warmup=300, draws=300)


def small(case, **kw):
    return dataclasses.replace(case, sampler=dataclasses.replace(case.sampler, **{**SMALL, **kw}))


@pytest.fixture(scope="module")
def cf11002():
    return reconstruct(load_case("cases/cf11002.yaml"), progress=False)


def test_cf11002_interval_contains_true_speed(cf11002):
    # Appendix 2, Part 1, row CF11002: v0 = 58.60 ft/s = 17.86 m/s (Table 2 prints 17.89 m/s).
    kmh = cf11002.summary["speeds"]["fusion"]["kmh"]
    for true_ms in (17.86, 17.89):
        assert kmh["eti90"][0] <= true_ms * 3.6 <= kmh["eti90"][1]
    assert cf11002.diagnostics.passed, cf11002.diagnostics.failures
    assert cf11002.trustworthy


def test_cf11002_reports_least_squares_non_uniqueness(cf11002):
    # 3 evidence items, 4 unknowns: the paper's Q has a valley of minima, and the summary says so.
    lo, hi = cf11002.summary["speeds"]["fusion"]["least_squares_range_kmh"]
    assert hi - lo > 10
    assert cf11002.least_squares.q < 0.1  # Q in units of sigma^2: evidence met to within 0.3 sigma


def test_same_case_and_seed_give_identical_numbers():
    case = small(load_case("cases/cf11002.yaml"))
    a = inference.run_nuts(case, _components(case), progress=False).get_samples()
    b = inference.run_nuts(case, _components(case), progress=False).get_samples()
    for site in a:
        np.testing.assert_array_equal(np.asarray(a[site]), np.asarray(b[site]))
    shown = inference.run_nuts(case, _components(case), progress=True).get_samples()
    np.testing.assert_array_equal(np.asarray(a["speed_fusion"]), np.asarray(shown["speed_fusion"]))
    c = inference.run_nuts(small(case, seed=1), _components(case), progress=False).get_samples()
    assert not np.array_equal(np.asarray(a["speed_fusion"]), np.asarray(c["speed_fusion"]))


def test_compiled_loop_draws_what_numpyros_run_draws():
    """run_nuts starts the chains with numpyro's kernel init traced into one program and samples with its own
    loop, each compiled once per sampler and saved as a jax.export program (issue 12: a first case in a
    process no longer starts its chains op by op, a further case does not trace, lower and load its sampler
    again, a later process traces neither). For the first case of a fresh sampler and for a further case
    (other evidence, other seed):
    - a case's numbers do not depend on which cases ran before it in the process: the shared sampler's
      chains equal a fresh sampler's bit for bit;
    - the compiled start is numpyro's eager start (MCMC.run's) to rounding (XLA fuses its arithmetic);
    - from numpyro's start, the loop draws numpyro's MCMC.run chains bit for bit (deterministic sites,
      functions of each draw, to 1e-12: the saved program compiles their arithmetic in another order,
      seen on the pickup case's mixture weights, 1e-14 apart)."""
    import jax

    base = small(load_case("cases/cf11002.yaml"))
    further = small(dataclasses.replace(base, evidence=tuple(dataclasses.replace(e, value=1.02 * e.value)
                                                             for e in base.evidence)), seed=3)
    comps = _components(base)
    shape = inference.case_shape(base, comps)
    assert inference.case_shape(further, comps) == shape

    def fresh():  # a sampler of the shape as build_mcmc makes it, not the process's shared one
        kept = inference._SAMPLERS.pop(shape, None)
        try:
            return inference.build_mcmc(base, comps, progress=False)
        finally:
            inference._SAMPLERS.pop(shape, None)
            if kept is not None:
                inference._SAMPLERS[shape] = kept

    def states(mcmc):
        return {**mcmc.get_samples(group_by_chain=True), **mcmc.get_extra_fields(group_by_chain=True)}

    def assert_same(mine, ref, latent, what):
        assert set(mine) == set(ref)
        for site in ref:
            if site in latent:  # the chains themselves, and the sampler's statistics: bit for bit
                np.testing.assert_array_equal(np.asarray(mine[site]), np.asarray(ref[site]), err_msg=f"{what}: {site}")
            else:
                np.testing.assert_allclose(np.asarray(mine[site]), np.asarray(ref[site]), rtol=1e-12, atol=1e-300,
                                           err_msg=f"{what}: {site}")

    shared, loops = fresh(), []
    for i, case in enumerate((base, further)):
        data, key = inference.case_data(case, comps), jax.random.PRNGKey(case.sampler.seed)
        mine = states(inference.run_nuts(case, comps, progress=False, mcmc=shared))
        loops.append(shared.compiled_loop)
        latent = set(shared.last_state.z) | set(inference.SAMPLE_FIELDS[1:])
        alone = states(inference.run_nuts(case, comps, progress=False, mcmc=fresh()))
        for site in mine:
            np.testing.assert_array_equal(np.asarray(mine[site]), np.asarray(alone[site]), err_msg=f"case {i}: {site}")
        # The start: numpyro's eager kernel init, as MCMC.run calls it, against the compiled one.
        keys = jax.random.split(key, shared.num_chains)
        eager = fresh().sampler.init(keys, shared.num_warmup, None, model_args=(data,), model_kwargs={})
        args = (keys, data, None, None)
        compiled = inference._start_program(shared, args)(*args)
        assert jax.tree.structure(compiled) == jax.tree.structure(eager)
        for a, b in zip(jax.tree.leaves(compiled), jax.tree.leaves(eager)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-9, atol=1e-12, err_msg=f"case {i}: start")
        # The loop, from numpyro's start, against numpyro's MCMC.run.
        ref = fresh()
        inference.run_mcmc(ref, key, data, show_progress=False, extra_fields=inference.SAMPLE_FIELDS[1:])
        draws, _ = shared.compiled_loop(eager, data)
        from_eager = {**{k: np.swapaxes(v, 0, 1) for k, v in draws[0].items()},
                      **{f: np.swapaxes(v, 0, 1) for f, v in zip(inference.SAMPLE_FIELDS[1:], draws[1:])}}
        assert_same(from_eager, states(ref), latent, f"case {i}")
    assert loops[0] is loops[1]  # the further case ran the first one's compiled loop
    # to_datatree skips arviz's dims inference (the model has no plates): the same dims and values as with it.
    import arviz as az

    inferred, ours = az.from_numpyro(shared), inference.to_datatree(shared, further, comps)
    assert ours["sample_stats"].to_dataset().equals(inferred["sample_stats"].to_dataset())
    post, full = ours["posterior"].to_dataset(), inferred["posterior"].to_dataset()
    kept = [v for v in post.data_vars if v != "group"]
    assert kept and all(post[v].equals(full[v]) for v in kept)


def test_least_squares_compiles_once_per_shape():
    """The paper's least squares (Eq. 7) takes the case's numbers as arguments of one compiled objective per
    shape (issue 12): a further case of the shape reuses it, its answer does not depend on the case before
    it, and it is that case's Q: its residuals are its own evidence minus the model at the minimum."""
    base = load_case("cases/cf11002.yaml")
    further = dataclasses.replace(base, evidence=tuple(dataclasses.replace(e, value=1.02 * e.value)
                                                       for e in base.evidence))
    inference._LSQ.clear()
    first = inference.least_squares(base)
    objective = dict(inference._LSQ)
    second = inference.least_squares(further)
    assert inference._LSQ == objective and len(objective) == 1  # no second compile for the further case
    inference._LSQ.clear()
    alone = inference.least_squares(further)
    assert alone == second
    assert first.values != second.values
    v = second.values
    pred, ok = inference.predict_evidence(further, inference.speeds_from(further, v), v["e"], v["mu_frac"],
                                          v["gamma"])
    obs = np.array([e.value for e in further.evidence])
    sigma = np.array([e.sigma for e in further.evidence])
    assert bool(ok)
    np.testing.assert_allclose(second.residuals, obs - np.asarray(pred), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(second.q, np.sum(((obs - np.asarray(pred)) / sigma) ** 2), rtol=1e-6, atol=1e-12)


def test_draws_do_not_depend_on_the_ci_environment():
    """numpyro drops its progress bar by itself where CI or PYTEST_XDIST_WORKER is set, and with vectorized chains
    its bar's loop draws other numbers; reconstruct's sampler runs without the bar everywhere, so a process
    without those variables draws what this one does (issue 12). Failed before: 2 x 300 draws, other sha256."""
    import hashlib
    import os
    import subprocess
    import sys

    case = small(load_case("cases/cf11002.yaml"))
    assert case.sampler.chain_method == "vectorized"
    draws = np.asarray(inference.run_nuts(case, _components(case), progress=False).get_samples()["speed_fusion"])
    code = ("import hashlib, sys, numpy as np\n"
            f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
            "import test_reconstruct as T\n"
            "c = T.small(T.load_case('cases/cf11002.yaml'))\n"
            "m = T.inference.run_nuts(c, T._components(c), progress=True)\n"
            "print(hashlib.sha256(np.asarray(m.get_samples()['speed_fusion']).tobytes()).hexdigest())\n")
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "PYTEST_XDIST_WORKER")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split()[-1] == hashlib.sha256(draws.tobytes()).hexdigest(), out.stderr[-2000:]


def _components(case):
    from bayes_sideswipe.priors import load_priors

    return inference.prior_components(load_priors(case.collision.priors_file, case.collision.priors_version),
                                      case.collision)


def test_inconsistent_evidence_is_flagged_not_confident():
    """A yaw rate the physics cannot produce with that ΔV: the result must say it is unreliable."""
    case = load_case("cases/cf11002.yaml")
    items = tuple(dataclasses.replace(i, value=-i.value) if i.kind == "yaw_rate" else i for i in case.evidence)
    # SMALL as test_same_case_and_seed_give_identical_numbers: one compiled sampler for both (issue 12)
    rec = reconstruct(small(dataclasses.replace(case, evidence=items)), progress=False)
    assert not rec.trustworthy
    assert any("yaw_rate" in p for p in rec.summary["problems"])


def test_simulation_based_calibration_reduced():
    """Reduced SBC (the full one is bench/sbc.py): coverage of 50 % and 90 % intervals, rank uniformity.

    With the new base model's latents in play: uncertain k, d and phi (validate's sds), the non-sideswipe
    latent does not enter (a sideswipe case), and the shipped model discrepancy in the likelihood and in
    the simulated evidence.
    """
    import math

    case = load_case("cases/cf11002.yaml")
    (v,) = case.vehicles
    uncertain = dataclasses.replace(v, uncertainty=(("radius_of_gyration", 0.08), ("d", 0.05),
                                                    ("phi", math.radians(3.0))))
    case = dataclasses.replace(case, vehicles=(uncertain,))
    n = 24
    cal = simulate_and_reconstruct(case, n, seed=7, sampler=dataclasses.replace(case.sampler, **SMALL))
    cov = cal.coverage()
    # Binomial(24, p): the bounds below have probability < 0.3 % of being crossed by a calibrated sampler.
    assert 5 <= cov[0.5] * n <= 19, cov
    assert cov[0.9] * n >= 17, cov
    assert cal.rank_uniformity_p() > 0.001


def _with_effect(tmp_path, params_yaml):
    text = open("cases/cf11002.yaml").read().replace('schema_version: "1.0"', 'schema_version: "1.1"')
    text = text.replace("collision:\n", "collision:\n  effects:\n    - effect: tire_impulse\n" + params_yaml, 1)
    path = tmp_path / "cf11002_tire.yaml"
    path.write_text(text)
    return load_case(path)


def test_case_effect_enters_the_physics_exactly(tmp_path):
    """A fixed tire-ground impulse tau adds -tau to the barrier test's longitudinal ΔV and nothing else."""
    base = load_case("cases/cf11002.yaml")
    tire = _with_effect(tmp_path, "      params:\n        - {name: tau, value: 0.7}\n")
    args = ([17.86], 0.0, 0.85, np.radians(74.63))
    p0, _ = inference.predict_evidence(base, *args)
    p1, _ = inference.predict_evidence(tire, *args)
    kinds = [e.kind for e in base.evidence]
    diff = dict(zip(kinds, np.asarray(p1) - np.asarray(p0)))
    assert diff["delta_v_long"] == pytest.approx(-0.7, rel=1e-9)
    assert diff["delta_v_lat"] == pytest.approx(0.0, abs=1e-12) and diff["yaw_rate"] == pytest.approx(0.0, abs=1e-12)
    assert inference.effect_sites(tire) == []  # fixed: nothing to sample


@pytest.mark.slow
def test_sampled_effect_parameter_is_reported_and_diagnosed(tmp_path):
    case = small(_with_effect(tmp_path, "      params:\n        - {name: tau, mean: 0.5, sd: 0.1}\n"))
    rec = reconstruct(case, progress=False)
    site = "effect_tire_impulse_tau"
    assert site in rec.summary["diagnostics"]["rhat"]
    eff = rec.summary["effects"]
    assert eff["selected"] == ["tire_impulse"]
    # The evidence cannot tell tau from speed: its posterior stays near its prior N(0.5, 0.1).
    assert abs(eff["parameters"][site]["posterior"]["median"] - 0.5) < 0.05
    assert abs(rec.prior_draws[site].mean() - 0.5) < 0.01
