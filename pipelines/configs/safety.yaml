# The safety campaign (issue 12): the paper experiment's filter and shipped policies on randomized,
# adversarial scenarios. `ecoassist run --config pipelines/configs/safety.yaml`.
extends: paper
name: safety
description: "10,000+ randomized episodes: 45 s windows of every shipped cycle, 5-10 t, grades up to 6 %,
  both drivers with randomized parameters, lead emergency stops (up to 10 m/s2, beyond the filter's
  8 m/s2 limit on purpose), cut-ins and stop-and-go waves; baseline_ecbf and rl_ecbf, a tenth also
  without the filter"
shipped_policies: paper
campaign:
  cycles: [artemis_urban, nycc, wltc3b, hwfet, us06, ftp75]
  controllers: [baseline_ecbf, rl_ecbf]
  seeds: [0, 1, 2, 3, 4]
  workers: 2
  traces: failures
  randomized:
    scenarios: 5000
    seed: 12
    window_s: 45
    mass_kg: [5000, 10000]      # the plant's (and the filter's) mass range, paper parameter set
    grade_rad: [-0.06, 0.06]
    initial_gap_m: [5, 80]
    drivers: [conscientious, distracted]
    tau_s: [0.8, 2.5]
    a_max_mps2: [0.8, 1.5]
    lead_noise_mps: [0.0, 1.0]
    unfiltered_share: 0.1
    events:
      emergency_brake: 0.6
      brake_decel_mps2: [2.0, 10.0]
      brake_at_closest: 0.5
      headway_s: [1.0, 3.5]     # fires where the truck follows closer than this (IDM headways: 0.8-2.5 s + jam gap)
      cut_in: 0.2
      cut_in_gap_m: [4.0, 30.0]
      stop_and_go: 0.15
