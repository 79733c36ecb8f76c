name: paper
description: Paper Table 1 truck, reward weights and MPO hyperparameters; training
  randomization as in section 4
plant:
  params: paper
  fmu: null
  map: null
  vehicle: null
  step_s: 0.1
reward:
  w_a: 0.65
  w_f: 0.2
  w_T: 0.05
  w_g: 0.05
  w_pr: 0.05
  accel_norm_mps2: 1.0
  fuel_norm_gps: null
  torque_norm_nm: null
  gear_norm: 1.0
  quantile: 0.9
ecbf:
  enabled: true
  gains:
  - 0.8
  - 2.0
  z0_m: 2.0
  lead_accel: radar
  braking_row: false
  braking_decel_mps2: 3.5
  stopping_row: true
  lead_decel_max_mps2: 8.0
  delay_s: null
  worst_case_lead_decel_mps2: 5.0
  margin_mps2: null
agent:
  hidden_sizes:
  - 64
  - 64
  batch_size: 128
  num_samples: 10
  gamma: 0.95
  retrace_steps: 8
  actor_lr: 3.0e-05
  critic_lr: 0.0003
  epsilon_mean: 0.01
  epsilon_stddev: 1.0e-06
  init_alpha_stddev: 1000.0
  epsilon_discrete: 0.0025
  demo_ratio: 0.25
  compile: true
training:
  cycle: ftp75
  total_steps: 40000
  agent_period: 5
  seed: 0
  checkpoint_every: 5000
  checkpoint_replay: true
  randomization:
    mass_kg:
    - 5000.0
    - 10000.0
    initial_gap_m:
    - 10.0
    - 350.0
    grade_rad:
    - -0.03
    - 0.03
    grade_profile_probability: 0.5
    lead_noise_mps:
    - 0.0
    - 1.5
    drivers:
    - conscientious
    - distracted
    tau_s:
    - 1.0
    - 2.5
    a_max_mps2:
    - 0.8
    - 1.5
  initial_gap_m: 20.0
  warm_start:
    enabled: true
    clone_steps: 10000
    clone_epochs: 150
    critic_steps: 5000
    fit_std: false
    keep_demos: true
  validate_every: 1
  validation:
    masses_kg:
    - 5000.0
    - 7500.0
    - 10000.0
    seed: 1000003
    driver: conscientious
  policy:
    mode: residual
    residual_scale: 0.0
    baseline_dwell_s: 4.0
    dwell_factors:
    - 0.5
    - 2.0
    follow_probability: 0.9
campaign:
  cycles:
  - artemis_urban
  - nycc
  - wltc3b
  - hwfet
  - us06
  masses_kg:
  - 7500.0
  grades_rad:
  - 0.0
  drivers:
  - name: conscientious
    initial_gap_m: 20.0
  - name: distracted
    initial_gap_m: 350.0
  controllers:
  - baseline
  - baseline_dwell
  - baseline_ecbf
  - baseline_tuned_ecbf
  - rl_ecbf
  - rl
  seeds:
  - 0
  - 1
  - 2
  - 3
  - 4
  baseline_dwell_s: null
  workers: 2
