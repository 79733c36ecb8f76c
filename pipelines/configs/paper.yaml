# The paper's experiment (Hailemichael et al., sections 4-5): train on FTP-75 with randomization and
# the ECBF on, evaluate on ARTEMIS Urban with a conscientious and a distracted driver.
name: paper
description: "Paper Table 1 truck, reward weights and MPO hyperparameters; training randomization as in section 4"
plant:
  params: paper            # Table 1 exactly (C_d 0.08 as printed); `realistic` for C_d 0.63
  step_s: 0.1
reward:                    # eq. 1 weights [w_a, w_f, w_T, w_g, w_pr]
  w_a: 0.65
  w_f: 0.2
  w_T: 0.05
  w_g: 0.05
  w_pr: 0.05
  accel_norm_mps2: 1.0
  gear_norm: 1.0
  quantile: 0.9            # a_req(v): 90 % quantile of the driver's demand per speed bin
ecbf:
  enabled: true
  gains: [0.8, 2.0]        # K_alpha
  z0_m: 2.0
  lead_accel: radar
  margin_mps2: null         # robust margin: the vehicle spec's identified residual (0 for our truck)
  # The paper's ECBF row alone assumes unbounded braking: with 5 m/s2 brakes and a truck that reaches
  # 40 m/s (C_d 0.08), an aggressive exploring agent collided in 6 of 17 training episodes. The
  # stopping row keeps, from every admitted state, the truck able to stop behind a lead that brakes
  # at up to 8 m/s2 (a car's full braking; more than the truck's own 5 m/s2), after one plant step.
  # (The closing-speed braking row, braking_row, protects against a lead that holds its speed only.)
  braking_row: false
  braking_decel_mps2: 3.5
  stopping_row: true
  lead_decel_max_mps2: 8.0
# MPO hyperparameters (ecoassist/agents/mpo/config.py; MPOConfig.paper() is Table 1). Deviations, with
# the evidence in the README ("Training: what we found"): 2x64 MLPs (4x the updates/s of 2x256,
# `make bench`), batch 128 with 10 action samples, gamma 0.95, Retrace over 8 steps, actor lr 3e-5 and
# critic lr 3e-4 (paper 1e-5 both), epsilon_mean 0.01 (paper 0.1); acme's trust region for the std
# (epsilon_stddev 1e-6, alpha_std starting at 1000) and the categorical (0.0025); a quarter of every
# batch from the baseline's demonstrations.
agent:
  hidden_sizes: [64, 64]
  batch_size: 128
  num_samples: 10
  gamma: 0.95
  retrace_steps: 8
  actor_lr: 3.0e-5
  critic_lr: 3.0e-4
  epsilon_mean: 0.01
  epsilon_stddev: 1.0e-6
  init_alpha_stddev: 1000.0
  epsilon_discrete: 0.0025
  demo_ratio: 0.25
  compile: true            # torch.compile the learner's loss: about 2x the updates/s on a CPU (make bench)
training:
  cycle: ftp75
  total_steps: 40000       # agent steps (0.5 s each): 10.7 FTP-75 episodes, 5000 of them critic-only
  agent_period: 5          # the agent acts every 0.5 s; the ECBF projects every 0.1 s plant step
  seed: 0
  checkpoint_every: 5000
  initial_gap_m: 20.0
  validate_every: 1        # keep the policy with the best mean reward on the validation episodes
  validation:              # randomized FTP-75 episodes (never an evaluation cycle), one per mass
    masses_kg: [5000, 7500, 10000]
    driver: conscientious
  # The residual policy (not in the paper; Kerbel et al. 2022) corrects the anti-chatter baseline with
  # its dwell tuned on the validation episodes: no torque correction (residual_scale 0: any bias of the
  # torque costs reward at once, the tracking term being a sharp peak), and per step a choice of the
  # baseline's dwell (half, its own, double). It starts exactly at the tuned baseline. With the paper's
  # plain torque and gear steps, from scratch or cloned, MPO fell far below the baseline (README).
  policy:
    mode: residual
    residual_scale: 0.0
    dwell_factors: [0.5, 2.0]
  # The baseline's driving (10 000 agent steps) is kept as demonstrations in replay; then 5000
  # critic-only steps with the starting policy exploring, before MPO moves the actor.
  warm_start:
    enabled: true
    clone_steps: 10000
    clone_epochs: 150
    critic_steps: 5000
  randomization:
    mass_kg: [5000, 10000]
    initial_gap_m: [10, 350]
    grade_rad: [-0.03, 0.03]
    grade_profile_probability: 0.5
    lead_noise_mps: [0.0, 1.5]
    drivers: [conscientious, distracted]
    tau_s: [1.0, 2.5]
    a_max_mps2: [0.8, 1.5]
campaign:
  cycles: [artemis_urban, nycc, wltc3b, hwfet, us06]   # every shipped cycle but the training one
  masses_kg: [7500]
  grades_rad: [0.0]
  drivers:
    - {name: conscientious, initial_gap_m: 20}
    - {name: distracted, initial_gap_m: 350}
  # baseline_tuned_ecbf: the anti-chatter baseline with its dwell chosen on the validation episodes
  # (`ecoassist tune-baseline`, runs/<name>/baseline_tuning.json), behind the same filter as baseline_ecbf;
  # sb3_ecbf, sb3_residual_ecbf: the peer, stable-baselines3 SAC on the same task and budget, from scratch
  # on the paper's action and on the residual one (`train --agent sb3-sac [--sb3-action residual]`,
  # policies/sb3_sac[_residual]_seed<k>.pt), behind the same filter
  controllers: [baseline, baseline_dwell, baseline_ecbf, baseline_tuned_ecbf, rl_ecbf, sb3_ecbf, sb3_residual_ecbf,
                rl]
  seeds: [0, 1, 2, 3, 4]
  sb3_seeds: [0, 1, 2]       # the peer's shipped seeds (pipelines/policies/paper/TRAINING.md)
  baseline_dwell_s: null     # baseline_dwell / baseline_ecbf (continuity): max(2 s, 2 x shift time) = 2 s here
  workers: 2
