name: oem_demo_tiny
description: a tiny residual policy on the 6-gear oem_demo FMU, for the assistant export's equivalence figures (README, "Taking the assistant to your toolchain")
plant:
  fmu: fmu/build/oem_demo.fmu
  map: models/signal_maps/oem_demo.yaml
  vehicle: runs/oem_demo_tiny/vehicle.yaml
agent: {hidden_sizes: [32, 32], batch_size: 32, num_samples: 4, learning_starts: 100, retrace_steps: 5}
training:
  cycle: nycc
  total_steps: 3000
  agent_period: 5
  checkpoint_every: 1500
  warm_start: {enabled: false}
  policy: {mode: residual, residual_scale: 0.2, baseline_dwell_s: 4.0}
campaign:
  cycles: [artemis_urban]
  drivers: [{name: conscientious, initial_gap_m: 20}]
  controllers: [rl_ecbf]
  seeds: [0]
  workers: 1
