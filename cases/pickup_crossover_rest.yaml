# The paper's example reconstruction with scene evidence: rest positions (schema 1.2).
#
# VARIANT of cases/pickup_crossover.yaml (read that file's comments first):
# the same vehicles, collision and Table 5 evidence, plus where the two
# vehicles came to rest. The paper prints no rest positions; the ones below
# are ASSUMED: they are where bayes_sideswipe.trajectory takes the two
# vehicles from the separation state of our least-squares solution of the
# base case (pickup 59.4 km/h, e = 0.04, mu/mu0 = 77 %, Gamma = 83 deg),
# which reproduces the paper's departure angles (167.4 deg, -8.1 deg), with
# the post-impact wheel states below and the dry-asphalt mid-range drag
# factor 0.715, rounded to 0.1 m (python bench/assumed_rest_positions.py
# prints them). They are consistent with the departure
# angles by construction; what they add is the distance travelled, which
# the angles alone do not give. See README, "Scene evidence".
#
# Source: R. M. Brach, R. M. Brach, K. Pongetti, "Analysis of High-Speed
# Sideswipe Collisions Using Data from Small Overlap Tests" (SAE), section
# EXAMPLE RECONSTRUCTION: Figure 13 (scale diagram), Table 5 (input data),
# Figure 15 (Solver constraints). The paper finds v1 = 40.8 mph (65.6 km/h)
# with e = 0.158 and mu/mu0 = 70.8 % by least squares.
#
# Layout and rules: docs/case-files.md. Quantities carry their unit as a
# string; a bare number is SI, except angles, which must carry a unit.
#
# Global frame (bayes_sideswipe.pim): x to the right of Figure 13, y up the
# page, angles counter-clockwise. The pickup travels right to left (heading
# 180 deg) in the upper lane; the crossover travels left to right (heading
# 0 deg), drifts left of the centre line and the two LEFT front corners
# engage (phi > 0 for both). The contact normal then points from the pickup
# down into the crossover.
#
# ASSUMED VEHICLE DATA. The paper does not print the vehicle data of its
# Figure 14 spreadsheet; the values below are typical of the two body styles
# and are this case's assumptions, not the paper's. With them, PIM at the
# paper's solution (v1 = 65.6 km/h, e = 0.158, mu/mu0 = 70.8 %) and a crush
# surface at Gamma = 80 deg (test frame) gives departure angles 166.0 deg and
# -10.5 deg and a crossover delta_v_long of -34.4 km/h: within the accuracy
# of the Table 5 evidence below (3 deg, 3.25 km/h).

schema_version: "1.2"
name: pickup_crossover_rest
description: >-
  Full-size pickup (vehicle 1, no EDR, speed to be reconstructed) and a
  crossover utility vehicle (vehicle 2, EDR) that drifted left of the centre
  line of a two-lane road; small-overlap left-front to left-front sideswipe.
  Brach, Brach & Pongetti, Example Reconstruction, Figure 13 and Table 5
  (paper's least-squares result: v1 = 65.6 km/h, e = 0.158, mu/mu0 = 70.8 %).
configuration: vehicle

vehicles:
  - name: pickup                  # Veh 1: the first vehicle sets the frame of the gamma bounds
    mass: "2400 kg"               # ASSUMED: full-size pickup with driver (curb ~2200-2500 kg)
    radius_of_gyration: "1.65 m"  # ASSUMED: yaw inertia = k^2 m = 6534 kg m^2, typical of a full-size pickup
    heading: "180 deg"            # right to left in Figure 13
    impact_centre:
      d: "2.43 m"                 # ASSUMED: impact centre ~2.30 m ahead of the CG (d cos phi) ...
      phi: "19 deg"               # ... and ~0.79 m to the left (d sin phi): inside the left headlamp,
                                  #     ~0.2 m in from the side of a ~2.0 m wide truck
    speed:
      unknown: true               # the quantity to reconstruct (Table 5: "TBD")
      prior:
        low: "0 km/h"
        high: "200 km/h"          # broad: anything a pickup on a two-lane road could do
    travel_angle: "0 deg"         # no sideslip: travelling along its lane
    post_impact:                  # ASSUMED (no scene data in the paper)
      surface: dry_asphalt        # two-lane rural road; drag-factor prior 0.55-0.88
      axles: {front: "1.55 m", rear: "2.15 m", track: "1.70 m"}   # typical full-size pickup, 3.7 m wheelbase
      wheels:
        left_front: {state: damaged, drag: 0.5, steer: "5 deg"}    # the struck corner: wheel pushed back
    assumptions: >-
      Typical full-size pickup; the paper does not give the vehicle data (its
      Figure 14 is not reproduced in print): mass 2400 kg, radius of gyration
      1.65 m, impact centre 2.30 m ahead of and 0.79 m left of the CG.

  - name: crossover               # Veh 2: crossover utility vehicle with an EDR
    mass: "1750 kg"               # ASSUMED: mid-size crossover with driver
    radius_of_gyration: "1.45 m"  # ASSUMED: yaw inertia = k^2 m = 3679 kg m^2
    heading: "0 deg"              # ASSUMED: left to right, parallel to the pickup; the text gives
                                  # no angle between the headings, so none is assumed here
    impact_centre:
      d: "1.75 m"                 # ASSUMED: ~1.60 m ahead of the CG (d cos phi) ...
      phi: "23.6 deg"             # ... and ~0.70 m to the left (d sin phi) on a ~1.85 m wide body
    speed:
      # The paper fixes this speed at the EDR value (109.4 km/h). Here it is
      # sampled, with the EDR reading as evidence (sigma 1 km/h by default), so
      # the EDR's accuracy propagates to the pickup's speed. To follow the
      # paper exactly, replace these lines by  known: "109.4 km/h"  and delete
      # the "speed" evidence item below.
      unknown: true
      prior:
        low: "50 km/h"
        high: "170 km/h"          # wide around the EDR reading; the evidence decides
    post_impact:                  # ASSUMED (no scene data in the paper)
      surface: dry_asphalt
      axles: {front: "1.15 m", rear: "1.55 m", track: "1.60 m"}   # typical crossover, 2.7 m wheelbase
      wheels:                     # ASSUMED: the driver braked hard after the impact (ABS at the
                                  # friction limit, modelled as locked); the struck wheel drags
        left_front: {state: damaged, drag: 0.5, steer: "-5 deg"}
        right_front: {state: locked}
        left_rear: {state: locked}
        right_rear: {state: locked}
    assumptions: >-
      Typical crossover utility vehicle; the paper does not give the vehicle
      data: mass 1750 kg, radius of gyration 1.45 m, impact centre 1.60 m
      ahead of and 0.70 m left of the CG.

collision:
  # The paper's point: the evidence, not the analyst, decides whether this
  # was a sideswipe. vehicle_any is the mixture of the vehicle-to-vehicle
  # sideswipe and non-sideswipe priors; the result reports P(sideswipe).
  prior_group: vehicle_any
  priors: {version: 1}              # pinned: iihs-appendix2-v1, so new versions do not move the README numbers
  bounds:                         # the paper's Solver constraints, Figure 15
    e: [0, 0.5]                   # constraints #1, #2 (cell B8)
    mu_frac: ["5 %", "100 %"]     # constraints #3, #4 (cell B9, in % of mu0)
    gamma: ["70 deg", "90 deg"]   # constraints #5, #6 (cell B12); test frame: from the
                                  # pickup's heading toward its struck (left) side

evidence:                         # Table 5
  - kind: speed
    vehicle: crossover
    value: "109.4 km/h"           # Table 5, "Initial Speed" (68.0 mph)
    source: EDR (pre-impact speed)
    # sigma omitted: 1 km/h, 49 CFR 563.8 Table III accuracy of "speed, vehicle indicated"
  - kind: delta_v_long
    vehicle: crossover
    value: "-32.5 km/h"           # Table 5 prints the magnitude, 32.5 km/h (20.2 mph); the EDR
                                  # records a frontal deceleration as negative
    source: EDR (maximum longitudinal delta-V)
    # sigma omitted: 10 % of |value| = 3.25 km/h, 49 CFR 563.8 Table III accuracy of delta-V
  - kind: departure_angle
    vehicle: pickup
    value: "167.4 deg"            # Table 5: direction of the pickup's CG after impact
    source: tire marks (scene survey, Figure 13)
    # sigma omitted: 3 deg, this project's default for a CG direction from tire marks
  - kind: departure_angle
    vehicle: crossover
    value: "-8.1 deg"             # Table 5
    source: tire marks (scene survey, Figure 13)
  - kind: rest_position           # ASSUMED (see the top of this file); scene frame: origin at the impact point
    vehicle: pickup
    value: {x: "-27.4 m", y: "-5.4 m"}
    source: ASSUMED scene survey (CG placed from the four tire positions)
    # sigma omitted: 0.5 m per coordinate, this project's default for a rest position
  - kind: rest_position
    vehicle: crossover
    value: {x: "36.1 m", y: "-5.2 m"}
    source: ASSUMED scene survey

sampler:
  # Fewer draws than the base case and sequential chains: every leapfrog step
  # integrates both trajectories (forward-mode gradients, about 8 ms), so the
  # run is minutes, not seconds (README, "Scene evidence").
  chains: 4
  warmup: 500
  draws: 1000
  seed: 0
  chain_method: sequential
  target_accept: 0.9
