"""Model criticism with records that give neither their group (a per-test mixture) nor d and Gamma (the crush geometry instead); issue 11."""

import numpy as np
import pytest
from check_databases import SEED

from bayes_sideswipe import check as C
from bayes_sideswipe import synthetic
from bayes_sideswipe.errors import InputError

pytestmark = pytest.mark.slow

SHORT = {"chains": 2, "warmup": 200, "draws": 200}
OPEN = 12  # tests whose group is withheld


def _open_database():
    """An off-model database (non-sideswipe mu/mu0 spread over [0.975, 1]) with the group of the first 12 withheld."""
    records, truth = synthetic.generate(40, seed=SEED, nuisance="off")
    records = records.copy()
    records.loc[records.index[:OPEN], "group"] = None
    return records, truth["tests"].iloc[:OPEN]


@pytest.fixture(scope="module")
def open_fit():
    """A short base fit (2 x (200 + 200), default priors) of :func:`_open_database`: (fit, data, meta, truth)."""
    records, truth = _open_database()
    settings = C.Settings(**SHORT)
    data, meta = C.prepare(records, settings)
    assert data["open_group"].sum() == OPEN and meta["arrays"]["group"][:OPEN] == [C.OPEN_GROUP] * OPEN
    return C.fit(data, (), settings), data, meta, truth


def test_open_group_chains_agree(open_fit):
    """An open-group test's mu/mu0 is one site, its group summed out (check._open_group_terms). With a site per
    group (session 21) this short run's R-hat of mu_frac reached 1.052 with the Bernstein e, and at check's full
    length the gate failed (R-hat 1.75, bulk ESS 7, 8 divergences); now, full length, max R-hat 1.003, bulk ESS
    >= 1431, no divergence (python bench/bench_check_open.py)."""
    f = open_fit[0]
    # a short run: too short for check's ESS gate (400), so only the chains' agreement is asked, on every site
    assert max(f.diagnostics["max_r_hat"].values()) < 1.05, f.diagnostics["max_r_hat"]
    assert f.diagnostics["divergences"] == 0


def test_open_group_tests_get_their_group_from_the_data(open_fit):
    f, data, meta, truth = open_fit
    p = C.p_sideswipe(f, data, meta["arrays"]["test_id"])
    assert list(p) == list(truth.test_id)
    print({t: (round(q, 3), g, round(m, 3)) for (t, q), g, m in zip(p.items(), truth.group, truth.mu_frac)})
    prob = np.asarray(list(p.values()))
    # p is the mean of each draw's P(sideswipe | mu/mu0); the share of the groups drawn from it agrees
    drawn = f.samples["sideswipe_z"].reshape(-1, data["obs"].shape[0])[:, :OPEN].mean(0)
    np.testing.assert_allclose(prob, drawn, atol=0.1)
    clear_s = (truth.group == "sideswipe").to_numpy() & (truth.mu_frac < 0.9).to_numpy()
    ns = (truth.group == "non_sideswipe").to_numpy()
    assert clear_s.sum() >= 3 and ns.sum() >= 3  # the database has both kinds among the open tests
    assert np.all(prob[clear_s] > 0.9), prob[clear_s]
    # a non-sideswipe mu/mu0 (0.975-1) is also a possible sideswipe value; the data still lean the right way
    assert np.all(prob[ns] < 0.5), prob[ns]
    # the group drawn per draw moves mu/mu0: a clear sideswipe's is well below the non-sideswipe range
    mu = np.median(C.mu_used({k: v.reshape((-1,) + v.shape[2:]) for k, v in f.samples.items()}, data), 0)
    assert np.all(mu[:OPEN][clear_s] < C.MU_NS_LOW)


def test_open_group_with_the_group_e_prior_is_refused():
    records, _ = _open_database()
    with pytest.raises(InputError, match=r"column 'group' is missing for test\(s\) .*e_prior 'bernstein'"):
        C.prepare(records, C.Settings(e_prior="group"))


def test_the_mixture_is_the_known_group_model_when_every_group_is_given():
    """With no open test, the model's density is the same as the plain one's (the mixture branch only adds terms for open tests)."""
    from numpyro.infer.util import log_density

    records, _ = synthetic.generate(12, seed=SEED, nuisance="off")
    data, _ = C.prepare(records, C.Settings())
    rng = np.random.default_rng(0)
    params = {"e": rng.uniform(0.05, 0.3, 12), "mu_frac": rng.uniform(0.7, 0.95, 12), "mu_ns_u": rng.uniform(0, 1, 12),
              "phi_z": np.zeros(12), "k": np.full(12, 1.45), "d_z": np.zeros(12), "pop_logit_mean": 1.5,
              "pop_log_conc": 2.5, "mu_ns_log_b": 0.5}
    plain = log_density(C.model, (data,), {"population": "learned"}, params)[0]
    mixed = log_density(C.model, (data,), {"population": "learned", "mixture": True}, params)[0]
    np.testing.assert_allclose(float(mixed), float(plain), rtol=1e-12)


@pytest.mark.parametrize("population", ["fixed", "learned"])
def test_an_open_group_tests_mu_has_the_two_groups_mixture_as_its_law(population):
    """An open test's mu/mu0 density (the model's, through numpyro) is P(s) Beta_s + P(ns) x the density of
    1 - 0.03 u, u ~ Beta(1, b): it integrates to one over (0, 1), and its group log-odds are the mixture
    weights' ratio at that mu/mu0 (a sideswipe for certain below 0.97)."""
    from numpyro.infer.util import log_density
    from scipy import integrate, stats
    from scipy.special import expit

    records, _ = synthetic.generate(12, seed=SEED, nuisance="off")
    records = records.copy()
    records.loc[records.index[:1], "group"] = None
    data, _ = C.prepare(records, C.Settings(population=population))
    data = {**data, "mask": np.zeros_like(data["mask"])}  # no measurement: the density is the prior's alone
    base = {"e": np.full(12, 0.1), "mu_frac": np.full(12, 0.9), "mu_ns_u": np.full(12, 0.5), "phi_z": np.zeros(12),
            "k": np.full(12, 1.45), "d_z": np.zeros(12), "pop_logit_mean": 1.5, "pop_log_conc": 2.5,
            "mu_ns_log_b": 0.5}
    if population == "learned":
        a_s, b_s = expit(1.5) * np.exp(2.5), (1 - expit(1.5)) * np.exp(2.5)
        b_ns = np.exp(0.5)
    else:
        (a_s, b_s), b_ns = data["mu_ab"][0], data["ns_b"][0]
    p_s = expit(data["logit_p_sideswipe"][0])

    def law(m):  # the mixture, by hand
        u = (1 - m) / (1 - C.MU_NS_LOW)
        ns = stats.beta(1, b_ns).pdf(u) / (1 - C.MU_NS_LOW) if 0 < u < 1 else 0.0
        return p_s * stats.beta(a_s, b_s).pdf(m) + (1 - p_s) * ns

    def model_terms(m):  # the model's log density with test 0's mu/mu0 at m, and its group log-odds
        params = {**base, "mu_frac": np.r_[m, base["mu_frac"][1:]]}
        lp, trace = log_density(C.model, (data,), {"population": population, "mixture": True}, params)
        return float(lp), float(trace["group_log_odds"]["value"][0])

    ref = model_terms(0.5)[0] - np.log(law(0.5))
    for m in (0.3, 0.9, 0.975, 0.99, 0.999):
        lp, log_odds = model_terms(m)
        assert lp - ref == pytest.approx(np.log(law(m)), abs=1e-9), m
        w_s = p_s * stats.beta(a_s, b_s).pdf(m)
        if m > C.MU_NS_LOW:
            assert expit(log_odds) == pytest.approx(w_s / law(m), rel=1e-9), m
        else:
            assert log_odds == np.inf
    total = sum(integrate.quad(law, lo, hi)[0] for lo, hi in ((0, C.MU_NS_LOW), (C.MU_NS_LOW, 1)))
    assert total == pytest.approx(1.0, abs=1e-6)


def _geometry_records(n=12):
    """Synthetic records, and the same records with d and Gamma replaced by a crush geometry that gives them
    (A_p 1.9 m; O_L from Eq. A5, O_W from Eq. A2 at the record's phi); only the records whose phi then lies
    on the crush line (Eqs. A3/A4), as a real vehicle's would."""
    records, _ = synthetic.generate(n, seed=SEED, nuisance="off")
    a_p = 1.9
    o_l = a_p / np.tan(records.gamma)  # Eq. A5: Gamma = pi/2 - atan(O_L / A_p)
    o_w = 2 * records.d * (a_p * np.sin(records.phi) + o_l * np.cos(records.phi)) / a_p  # Eq. A2
    on_line = (records.phi > np.arctan2(o_w / 2 - o_l, a_p)).to_numpy()
    assert on_line.sum() >= 3
    records, o_l, o_w = records[on_line].reset_index(drop=True), o_l[on_line].to_numpy(), o_w[on_line].to_numpy()
    geo = records.drop(columns=["d", "gamma"]).assign(overall_width=o_w, overlap=o_l / o_w, windshield_base=a_p - 0.2,
                                                       windshield_top=a_p + 0.2)
    return records, geo


def test_crush_geometry_gives_d_and_gamma_and_d_follows_phi():
    import jax

    from bayes_sideswipe import instruments as I

    records, geo = _geometry_records()
    plain, derived = I.records_to_arrays(records), I.records_to_arrays(geo)
    assert derived["d_from_geometry"].all() and not plain["d_from_geometry"].any()
    np.testing.assert_allclose(derived["d"], plain["d"], rtol=1e-12)
    np.testing.assert_allclose(derived["gamma"], plain["gamma"], rtol=1e-12)
    # at the record's phi the predictions agree; at another phi, d moves along the crush line (Eq. A2)
    pp, pd = I.physics_arrays(plain), I.physics_arrays(derived)
    one = {k: v[0] for k, v in pd.items()}
    same = {k: v[0] for k, v in pp.items()}
    phi0 = float(plain["phi"][0])
    args = (0.15, 0.85)
    np.testing.assert_allclose(I.predict_vector(one, *args, phi0, 1.45), I.predict_vector(same, *args, phi0, 1.45),
                               rtol=1e-10, atol=1e-12)
    phi1 = phi0 + 0.05
    d1 = float(derived["a_p"][0] * derived["overall_width"][0]
               / (2 * (derived["a_p"][0] * np.sin(phi1) + derived["overlap_length"][0] * np.cos(phi1))))
    assert abs(d1 - plain["d"][0]) > 0.01  # the test has teeth: d really moves
    moved = dict(same, d=jax.numpy.asarray(d1))
    np.testing.assert_allclose(I.predict_vector(one, *args, phi1, 1.45), I.predict_vector(moved, *args, phi1, 1.45),
                               rtol=1e-10, atol=1e-12)
    grad = jax.grad(lambda p: I.predict_vector(one, *args, p, 1.45)[2])(phi0)  # finite through the where
    assert np.isfinite(float(grad))


def test_a_record_with_neither_d_nor_geometry_is_refused_and_a_phi_off_the_crush_line_too():
    from bayes_sideswipe import instruments as I
    from bayes_sideswipe.errors import RecordError

    records, geo = _geometry_records()
    with pytest.raises(RecordError, match=r"mine.csv: column 'd' is required .* or give the crush geometry"):
        I.records_to_arrays(records.drop(columns=["d"]), source="mine.csv")
    off = geo.copy()
    off.loc[off.index[2], "phi"] = np.radians(90.5)
    with pytest.raises(RecordError, match=rf"mine.csv: test {off.test_id.iloc[2]}: d from the crush geometry"):
        I.records_to_arrays(off, source="mine.csv")
