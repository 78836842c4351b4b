# PPO residual on the paper expert: the main job's config and the shipped policy's.
# Shipped policy: python -m training.train --config configs/ppo_residual.yaml --total-timesteps 6000000
# One env copy per training world (cycled); evaluation uses other seeds (100000+).
name: ppo_residual
seed: 0
total_timesteps: 6000000
n_envs: 6
env:
  base_controller: paper
  residual_limit: [100.0, 10.0]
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
  ent_coef: 0.0
  net_arch: [64, 64]
  log_std_init: -2.5
eval:
  freq: 100000
  n_seeds: 4
checkpoint_freq: 500000
