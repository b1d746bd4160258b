"""Shared fixtures (the shipped IIHS database, the model-criticism checks) and the suite's scheduling hooks."""

import gc
import json
import os
import sys
import time

import pytest

from bayes_sideswipe import database


# Test modules by measured worker seconds, longest first (run of 2026-12-24 with the compile log;
# `python bench/suite_time.py LOG` prints the module table to refresh this from). Modules not listed follow,
# in collection order (a module left off runs last, after the other worker may have finished: the suite's
# tail). test_check_discrepancy (session 23) sits at its estimated 100 s.
LONGEST_FIRST = ("test_batch", "test_check_null", "test_priors_update", "test_check", "test_check_pairs",
                 "test_trajectory", "test_check_cli", "test_reconstruct", "test_hierarchical", "test_priors_safety",
                 "test_check_discrepancy", "test_validate", "test_report", "test_cli", "test_check_records",
                 "test_analysis", "test_check_sampler", "test_check_channels", "test_video", "test_pim", "test_doe",
                 "test_check_population", "test_distributions")


def pytest_configure(config):
    """Keep the order of :func:`pytest_collection_modifyitems` under pytest-xdist's loadfile.

    By default loadfile re-sorts modules by their number of tests (test_database.py's 162 quick ones first),
    and on two workers one finished 143 s after the other (issue 12).
    """
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(config, items):
    """Modules longest first (:data:`LONGEST_FIRST`; stable: each module keeps its tests' order).

    pytest-xdist's loadfile gives a worker the next module when it is nearly done with its last one, so
    longest-first is the usual list scheduling: on the measured times, 1536 and 1537 s of work for the two
    workers against 1608 and 1465 s in test-count order.
    """
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.module.__name__, len(rank)))


@pytest.fixture(scope="module", autouse=True)
def release_compiled_code():
    """After each test module, drop this process's compiled samplers and jitted functions.

    A pytest-xdist worker runs many modules; each compiled XLA executable keeps its
    JIT code mapped, and a worker that had compiled every module's samplers (about
    5 GB resident) aborted inside XLA while compiling or loading one more.
    """
    yield
    import jax

    for name, module in list(sys.modules.items()):
        if name.startswith("bayes_sideswipe"):
            for value in list(vars(module).values()):
                if callable(getattr(value, "cache_clear", None)):
                    value.cache_clear()  # functools caches of jitted functions
            for attr in ("_SAMPLERS", "_COMPILED"):
                if isinstance(getattr(module, attr, None), dict):
                    getattr(module, attr).clear()
    jax.clear_caches()
    gc.collect()


@pytest.fixture(scope="session")
def barrier():
    """Appendix 2, Part 1: the 41 vehicle-to-barrier tests (SI)."""
    return database.load_barrier_tests()


@pytest.fixture(scope="session")
def vehicle():
    """Appendix 2, Part 2: the 9 vehicle-to-vehicle tests, 18 rows (SI)."""
    return database.load_vehicle_tests()


# --- model criticism on databases with a hidden effect (tests/test_check_*.py) ---
# One `check` per database, computed once per test module; the modules are split so that
# pytest-xdist's loadfile runs them on both workers, and no process compiles every sampler.


@pytest.fixture(scope="module")
def check_candidates():
    from bayes_sideswipe import effects
    from check_databases import USER_EFFECT

    return effects.load_effects(["tire_impulse", "contact_moment", "marker_offset", USER_EFFECT])


@pytest.fixture(scope="module")
def hidden_check(check_candidates):
    """``hidden_check(effect, params, level)``: the check's report on a 40-test synthetic database."""
    import json

    from bayes_sideswipe import check, synthetic
    from check_databases import SEED

    cache = {}
    by = {c.name: c for c in check_candidates}

    def get(hidden=None, params=None, level="full"):
        key = (hidden, json.dumps(params, sort_keys=True), level)
        if key not in cache:
            effects = (by[hidden],) if hidden else ()
            records, truth = synthetic.generate(40, effects=effects, effect_params=(params,) if hidden else (),
                                                level=level, seed=SEED)
            settings = check.Settings(phi_prior_sd=truth["phi_prior_sd"], max_effects=1)
            cache[key] = check.run_check(records, check_candidates, settings, source=f"synthetic {key}")
        return cache[key]

    return get


# --- where the suite's time goes: BAYES_SIDESWIPE_COMPILE_LOG=FILE appends, per test (setup, call and
# teardown together), its wall time and the seconds JAX spent tracing, lowering and compiling (issue 12).

_COMPILE_LOG = os.environ.get("BAYES_SIDESWIPE_COMPILE_LOG")
_JAX_SECONDS = {}


def _record_jax_event(name, seconds, **kwargs):
    for key in ("backend_compile", "jaxpr_trace", "jaxpr_to_mlir"):
        if key in name:
            _JAX_SECONDS[key] = _JAX_SECONDS.get(key, 0.0) + seconds
    if "backend_compile" in name:
        _JAX_SECONDS["n_compiles"] = _JAX_SECONDS.get("n_compiles", 0) + 1
        if seconds >= 1.0:  # which functions the compile time goes to
            _JAX_SECONDS.setdefault("compiles", []).append([kwargs.get("fun_name", "?"), round(seconds, 2)])
    for key, event in (("cache_saved", "compile_time_saved_sec"), ("cache_read", "cache_retrieval_time_sec")):
        if name == f"/jax/compilation_cache/{event}":  # a persistent-cache hit: what it saved, what reading it took
            _JAX_SECONDS[key] = _JAX_SECONDS.get(key, 0.0) + seconds


if _COMPILE_LOG:
    from jax import monitoring

    monitoring.register_event_duration_secs_listener(_record_jax_event)

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        _JAX_SECONDS.clear()
        t0 = time.perf_counter()
        yield
        row = {"test": item.nodeid, "worker": os.environ.get("PYTEST_XDIST_WORKER", "main"),
               "wall": time.perf_counter() - t0, **_JAX_SECONDS}
        with open(_COMPILE_LOG, "a") as fh:
            fh.write(json.dumps(row) + "\n")
