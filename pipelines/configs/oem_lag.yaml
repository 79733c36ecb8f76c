# Issue 16: baseline_ecbf on the oem_demo FMU (0.3 s engine-torque lag) with its identified spec, on
# distracted drivers and lead emergency stops within the filter's 8 m/s2. The template of
# `python -m ecoassist.pipelines.lag_figures --variant V`, which identifies V's spec into runs/lag_V/ and
# fits this campaign to V (FMU, map, spec, mass range, cycles) for each of its three rows.
extends: safety.yaml
name: oem_lag
plant:
  fmu: fmu/build/oem_demo.fmu
  map: models/signal_maps/oem_demo.yaml
  vehicle: runs/lag_oem_demo/oem_demo_spec.yaml   # written by lag_figures --variant oem_demo
campaign:
  cycles: [artemis_urban, nycc, wltc3b, us06]
  controllers: [baseline_ecbf]
  seeds: [0]
  workers: 2
  traces: failures
  randomized:
    scenarios: 300
    seed: 16
    window_s: 45
    mass_kg: [5000, 10000]
    grade_rad: [-0.04, 0.04]
    initial_gap_m: [5, 80]
    drivers: [distracted]
    unfiltered_share: 0.0
    events:
      emergency_brake: 1.0
      brake_decel_mps2: [2.0, 8.0]
      brake_at_closest: 0.5
      headway_s: [1.0, 3.5]
      cut_in: 0.0             # a cut-in closer than the stopping distance is no test of the filter
      stop_and_go: 0.0
