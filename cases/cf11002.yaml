# IIHS small-overlap test CF11002 as a reconstruction (schema 1.0): a check
# case whose true answer is known.
#
# Source: R. M. Brach, R. M. Brach, K. Pongetti, "Analysis of High-Speed
# Sideswipe Collisions Using Data from Small Overlap Tests" (SAE): Table 2
# "Parameters for Test CF11002", the Video Analysis text after Figure 5, and
# Appendix 2 Part 1, row CF11002. The same numbers, with the paper's
# inconsistencies noted, are in src/bayes_sideswipe/data/cf11002_table2.yaml.
#
# The test speed, 58.60 ft/s (17.86 m/s, 64.3 km/h; Table 2 and Appendix 2),
# is what the reconstruction should find. It is deliberately NOT evidence:
# the speed is unknown here and must be recovered from the video ΔV and yaw
# rate alone.
#
# Layout and rules: docs/case-files.md.

schema_version: "1.0"
name: cf11002
description: >-
  IIHS test CF11002: 2008 Ford Fusion into the 15 cm flat steel wall
  (small overlap, left front). Treated as a reconstruction: the impact speed
  is unknown to the model; the true test speed is 58.60 ft/s = 17.86 m/s
  (64.3 km/h; Table 2, Appendix 2 Part 1). Vehicle data and the impact
  centre from Table 2 (d and phi are the paper's fitted values); evidence
  from the paper's video analysis.
configuration: barrier

vehicles:
  - name: fusion
    mass: "1619 kg"                 # Table 2, m
    yaw_inertia: "3166.3 kg*m^2"    # Table 2, I (metric value; the printed US value differs by 0.04 %)
    heading: "0 deg"                # Table 2, theta: the test frame itself
    impact_centre:
      d: "4.14 ft"                  # Table 2, "CG to impact center" (1.26 m), from Eq. A2 with phi
      phi: "29.00 deg"              # Table 2, phi_1 (fitted by the paper): left front, the barrier side
    speed:
      unknown: true
      prior:
        low: "0 km/h"
        high: "150 km/h"            # broad; the truth (64.3 km/h) is well inside
    assumptions: >-
      All vehicle data from the paper's Table 2. d and phi are the paper's
      least-squares values for this test, so this case is easier than a real
      reconstruction, where the impact centre is estimated from the crush.

collision:
  prior_group: barrier_sideswipe    # the paper classifies CF11002 as a sideswipe (mu/mu0 = 85.18 %)
  priors: {version: 1}              # pinned: iihs-appendix2-v1, so new versions do not move the README numbers
  # bounds omitted: e [0, 1], mu_frac [5 %, 100 %], gamma [0, 90] deg (test frame).
  # The paper's Gamma for this test, 74.63 deg from the geometry (Eq. A5), is
  # inside; it is left for the prior and the evidence to find.

evidence:
  # Post-impact changes from the paper's video analysis, in the vehicle's
  # pre-impact frame (x forward, y to the left). Appendix 2 row CF11002 prints
  # the reduction Delta V_x = v0 - V_x = 38.49 ft/s and the lateral change
  # 10.69 ft/s; the barrier pushes the car to its right, so in this frame
  # delta_v_lat is negative. The test starts without yaw, so the post-impact
  # yaw rate equals the change.
  #
  # Sigmas: the paper gives none. Its Figures 6-8 plot the frame-by-frame
  # video velocities, which scatter about a plateau from ~0.15 s on; the
  # paper averages the plateau. We take 0.3 m/s (about 1 ft/s) for each
  # velocity component and 5 deg/s (about 5 % of the yaw rate) as one
  # standard deviation of those averages: our judgement of that scatter, not
  # a number printed in the paper.
  - kind: delta_v_long
    vehicle: fusion
    value: "-38.49 ft/s"            # Appendix 2 Part 1, row CF11002: Delta V_x = 38.49 ft/s (a reduction)
    sigma: "0.3 m/s"
    source: video analysis (paper, Figures 5-6)
  - kind: delta_v_lat
    vehicle: fusion
    value: "-10.69 ft/s"            # Table 2 V_1y = 10.69 ft/s, pushed to the right = -y
    sigma: "0.3 m/s"
    source: video analysis (paper, Figures 5 and 7)
  - kind: yaw_rate
    vehicle: fusion
    value: "102.75 deg/s"           # Table 2 Omega_1; counter-clockwise (> 0): the car yaws to its left
    sigma: "5 deg/s"
    source: video analysis (paper, Figure 8)

# sampler omitted: 4 chains, 1000 warm-up, 1000 draws, seed 0, vectorized, target_accept 0.9
