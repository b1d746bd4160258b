"""Model criticism with records that do not give their group (issue 11): a per-test mixture."""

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


def test_open_group_tests_get_their_group_from_the_data():
    records, truth = _open_database()
    settings = C.Settings(**SHORT)
    data, meta = C.prepare(records, settings)
    assert data["open_group"].sum() == OPEN and meta["arrays"]["group"][:OPEN] == [C.OPEN_GROUP] * OPEN
    f = C.fit(data, (), settings)
    # a short run (2 x (200 + 200)): too short for check's ESS gate (400), so only the chains' agreement is asked
    assert max(f.diagnostics["max_r_hat"][k] for k in ("mu_frac", "mu_ns_u")) < 1.05, f.diagnostics["max_r_hat"]
    p = C.p_sideswipe(f, data, meta["arrays"]["test_id"])
    assert list(p) == list(truth.test_id)
    print({t: (round(q, 3), g, round(m, 3)) for (t, q), g, m in zip(p.items(), truth.group, truth.mu_frac)})
    prob = np.asarray(list(p.values()))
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
    with pytest.raises(InputError, match=r"column 'group' is missing for test\(s\) .*e_prior 'weak'"):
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
