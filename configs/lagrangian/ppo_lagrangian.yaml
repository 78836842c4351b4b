# PPO-Lagrangian from scratch (no expert): python -m training.lagrangian --config configs/lagrangian/ppo_lagrangian.yaml
# (Lagrangian configs live in configs/lagrangian/: every configs/*.yaml is a training.train TrainConfig.)
name: ppo_lagrangian
seed: 0
total_timesteps: 3000000
n_envs: 6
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
  cost_limit: 5.0
  lr_lambda: 0.01
  lambda_init: 0.0
  lambda_max: 100.0
