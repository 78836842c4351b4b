# PPO-Lagrangian from scratch (no expert) with the cost-normalised dual step (the measured choice of
# docs/results/dual_update/), trained across topologies: the six fixed chain worlds of the comparison
# and two fixed trees of 5 and 6 followers (not the evaluation's tree_7), meant to keep the cost limit
# on trees too (issue 19 item 4; procedural trees from scratch diverged: docs/results/dual_update/).
# models/ppo_lagrangian_topologies was trained with this file (under the name ppo_lagrangian, which its
# config.yaml keeps); it keeps the limit on fewer evaluation scenarios than the shipped ppo_lagrangian,
# so it is evaluated beside it, not instead of it:
# python -m training.lagrangian --config lagrangian/ppo_lagrangian_topologies
# (Lagrangian configs live in configs/lagrangian/: every configs/*.yaml is a training.train TrainConfig.)
name: ppo_lagrangian_topologies
seed: 0
total_timesteps: 3000000
n_envs: 8
env:
  base_controller: null
  terminate_on_violation: false
  residual_limit: [150.0, 50.0]
  decimation: 20
  reward: {error: 20.0, barrier: 0.1, trigger: 0.01, effort: 0.001, violation: 200.0}
train_scenarios:
  - {}
  - {param_spread: 0.2}
  - {position_noise: 0.3, heading_noise: 0.15}
  - {disturbance_amplitude: 5.0, disturbance_random: true}
  - {leader: circle}
  - {leader: figure_eight}
  - {n_followers: 5, parents: [0, 1, 1, 2, 3], phi_des: [0.0, 0.35, -0.35, 0.35, -0.35]}
  - {n_followers: 6, parents: [0, 1, 1, 2, 3, 4], phi_des: [0.0, 0.35, -0.35, 0.0, 0.0, 0.3]}
ppo:
  learning_rate: 3.0e-4
  lr_schedule: linear
  n_steps: 256
  batch_size: 1024
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  net_arch: [64, 64]
  log_std_init: -1.0
  zero_init_residual: false
eval:
  freq: 100000
  n_seeds: 4
checkpoint_freq: 500000
lagrangian:
  # per follower: the 5- and 6-robot trees add 11 of the 35 slots' episodes to the mean the dual step sees
  cost_limit: 5.0
  lr_lambda: 0.01
  lambda_init: 0.0
  lambda_max: 100.0
  # the integral term alone of the PID multiplier (training.sb3.lagrangian.pid_update): dual ascent on
  # the normalised error, clipped at the cap (docs/results/dual_update/); lr_lambda is ascent's, unused
  update: pid
  kp: 0.0
  ki: 10.0
  kd: 0.0
