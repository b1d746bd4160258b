# Default yaw radius of gyration by body style (case files: vehicles[i].body_style).
# Regenerate: bayes-sideswipe appendix2 --write-body-styles FILE (never edit by hand).
name: radius-of-gyration-by-body-style-v1
source: 'IIHS small-overlap barrier tests of Appendix 2 Part 1 (Brach, Brach & Pongetti): per test the
  yaw radius of gyration k in [1.1, 1.7] m with which the printed d, phi, Gamma, e, mu/mu0 reproduce the
  measured yaw rate (bayes-sideswipe appendix2); database sha256 dc1a8b88d0ccc257'
method: mean of each style's tests; sd = s sqrt(1 + 1/n), s = 0.066 m the within-style sd pooled over
  the styles (the predictive sd of a new vehicle of the style)
note: Effective radii for rigid-body PIM, not scale measurements. Styles with one or two tests (crossover,
  minivan, pickup, subcompact) rest on those vehicles alone (a Subaru Forester, a Honda Odyssey, two Toyota
  Tundras, a Fiat 500); prefer a measured or published inertia of the make and model where one exists.
styles:
  sedan:
    radius_of_gyration_m: 1.389
    sd_m: 0.067
    n: 33
    tests: [CEN1212, CEN1204, CF10017, CF11016, CF10001, CEN1205, CEN1211, CF10005, CF10024, CF11005,
      CF11014, CEN1203, CF11001, CF11015, CEN1201, CEN1202, CEN1213, CF10020, CF11002, CF11004, CF11012,
      CF11013, CF10003, CN12002, CEN1209, CF09005, CN12004, CEN1206, CEN1210, CF10027, CF10029, CEN1207,
      CF11006]
  pickup:
    radius_of_gyration_m: 1.486
    sd_m: 0.081
    n: 2
    tests: [CF10022, CF10025]
  crossover:
    radius_of_gyration_m: 1.171
    sd_m: 0.093
    n: 1
    tests: [CF10002]
  subcompact:
    radius_of_gyration_m: 1.25
    sd_m: 0.093
    n: 1
    tests: [CN12001]
  minivan:
    radius_of_gyration_m: 1.474
    sd_m: 0.093
    n: 1
    tests: [CN12003]
