# iihs-hierarchical-v3: hierarchical (partially pooled) priors for e, mu/mu0 and Gamma
#
# Barrier groups: posterior predictive of a NEW test from a numpyro model of the
#   Appendix 2 Part 1 barrier tests (bayes_sideswipe.hierarchical; docs/hierarchical.md);
#   each test's e, mu_frac and radius of gyration are latent, informed by its measured
#   Vx, Vy, Omega through PIM. Vehicle groups: copied from the v1 method-of-moments fit.
# Settings: {"chain_method": "sequential", "chains": 4, "dense_mass": false, "draws": 1000, "e_population": "censored", "n_predictive": 20000, "outlier_rule": "none", "robust": true, "seed": 0, "target_accept": 0.8, "warmup": 500}
# Diagnostics: max R-hat 1.0089, min ESS 573, divergences 0
# Database sha256: dc1a8b88d0ccc2571a7c9f16d2c45a4ea3da12c63d9cf59d2231c34fb1a78455
# Tests (41): CEN1212, CEN1204, CF10017, CF10023, CF11016, CF10001, CEN1205, CEN1211, CF10005, CF10024, CF11005, CF11014, CF10002, CEN1203, CF11001, CF11015, CEN1201, CEN1214, CEN1202, CEN1213, CN12001, CF10020, CF10028, CF11002, CF11004, CF11012, CF11013, CF10003, CN12002, CN12003, CEN1209, CF09005, CN12004, CEN1206, CEN1210, CF10027, CF10029, CF10022, CF10025, CEN1207, CF11006
# Posterior-predictive central 95% for a new test:
#   barrier_sideswipe.e: [0.000, 0.658]
#   barrier_sideswipe.mu_frac: [0.726, 0.967]
#   barrier_non_sideswipe.e: [0.000, 0.507]
#   barrier_non_sideswipe.mu_frac: [0.846, 1.000]
#
# Regenerate: python -m bayes_sideswipe.hierarchical fit --output FILE (never edit by hand).

prior_version: 3
name: iihs-hierarchical-v3
created: '2026-12-16'
package_version: 0.1.0
database_sha256: dc1a8b88d0ccc2571a7c9f16d2c45a4ea3da12c63d9cf59d2231c34fb1a78455
source: Brach, Brach & Pongetti, 'Analysis of High-Speed Sideswipe Collisions Using Data from Small Overlap
  Tests' (SAE), Appendix 2 Part 1 (vehicle-to-barrier) and Part 2 (vehicle-to-vehicle)
fit_method: 'barrier groups: hierarchical numpyro model (bayes_sideswipe.hierarchical): per-test latent
  e, mu_frac (e: censored Student-t(4) population per group, e = clip(raw, 0, 1), a point mass at e =
  0, group means partially pooled, non-centred; mu_frac: Beta + Uniform(0,1) contamination (robust) population
  per group, mean/concentration, logit group means partially pooled) and radius of gyration k ~ TruncNormal(loc,
  sd, low, high) = (1.4, 0.12, 1.0, 1.9) m; d, phi, Gamma fixed at the printed values; likelihood of measured
  Vx, Vy, Omega through PIM with sd 0.3 m/s, 0.3 m/s, 5 deg/s; outlier rule none; NUTS 4 chains x (500
  warmup + 1000 draws), target_accept 0.8, dense_mass False, sequential, float64, seed 0; e, mu_frac:
  Beta by the moments of 20000 posterior-predictive draws for a new test (min/max: the group''s printed
  test values); gamma: Normal of the printed values; vehicle groups: method of moments as in v1'
gamma_frame: Gamma_test is the angle from the (striking) vehicle's heading to the contact normal, measured
  toward the engaged side; a case maps it as Gamma_global = heading_1 + sign(phi_1) * Gamma_test
outlier_rule: 'none: all barrier tests kept; the robust population''s Uniform contamination absorbs outliers
  (CF11006)'
excluded_tests: []
groups:
  barrier_sideswipe:
    n: 25
    tests: [CEN1201, CEN1214, CEN1202, CEN1213, CN12001, CF10020, CF10028, CF11002, CF11004, CF11012,
      CF11013, CF10003, CN12002, CN12003, CEN1209, CF09005, CN12004, CEN1206, CEN1210, CF10027, CF10029,
      CF10022, CF10025, CEN1207, CF11006]
    e:
      distribution: beta
      a: 0.4404371979
      b: 2.391961053
      mean: 0.1554997422
      sd: 0.1851098007
      min: 0.0
      max: 0.555
    mu_frac:
      distribution: beta
      a: 24.40754138
      b: 3.582876933
      mean: 0.8719963063
      sd: 0.06204993525
      min: 0.718
      max: 0.959
    gamma:
      distribution: normal
      mean_deg: 74.404
      sd_deg: 1.615415323
      min_deg: 70.7
      max_deg: 77.6
  barrier_non_sideswipe:
    n: 16
    tests: [CEN1212, CEN1204, CF10017, CF10023, CF11016, CF10001, CEN1205, CEN1211, CF10005, CF10024,
      CF11005, CF11014, CF10002, CEN1203, CF11001, CF11015]
    e:
      distribution: beta
      a: 0.3610510435
      b: 3.028773035
      mean: 0.1065102599
      sd: 0.1472369963
      min: 0.0
      max: 0.279
    mu_frac:
      distribution: beta
      a: 2.582758587
      b: 0.04256173987
      mean: 0.9837879822
      sd: 0.06632787741
      min: 0.974
      max: 1.0
    gamma:
      distribution: normal
      mean_deg: 75.31875
      sd_deg: 1.544978425
      min_deg: 73.1
      max_deg: 77.6
  vehicle_sideswipe:
    n: 6
    tests: [CF09009, CF10010, CF11009, CF11017, CF11018, CF11019]
    e:
      distribution: beta
      a: 0.3808238388
      b: 7.988930859
      mean: 0.0455
      sd: 0.06808156872
      min: 0.0
      max: 0.177
    mu_frac:
      distribution: beta
      a: 75.08351248
      b: 11.4348426
      mean: 0.8678333333
      sd: 0.0362017495
      min: 0.816
      max: 0.9
    gamma:
      distribution: normal
      mean_deg: 76.41666667
      sd_deg: 3.110251865
      min_deg: 71.8
      max_deg: 80.7
  vehicle_non_sideswipe:
    n: 3
    tests: [CF11011, CF10012, CF10013]
    e:
      distribution: beta
      a: 2.197088854
      b: 29.95543096
      mean: 0.06833333333
      sd: 0.04382160806
      min: 0.018
      max: 0.098
    mu_frac:
      distribution: beta
      a: 27.76020915
      b: 0.3182222222
      mean: 0.9886666667
      sd: 0.01962990915
      min: 0.966
      max: 1.0
    gamma:
      distribution: normal
      mean_deg: 24.63333333
      sd_deg: 21.6956985
      min_deg: 0.0
      max_deg: 40.9
    warning: 'only 3 tests, Gamma 0-41 deg: CF10012 and CF10013 are 15 deg oblique (headings not collinear),
      CF11011 collinear; the Gamma Normal describes three different geometries, not a population. Use
      only with a sensitivity check.'
