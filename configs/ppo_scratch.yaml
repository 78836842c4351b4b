# PPO from scratch (no expert): the action is the whole torque command. For comparison with the
# residual agent: python -m training.train --config configs/ppo_scratch.yaml
name: ppo_scratch
seed: 0
total_timesteps: 3000000
n_envs: 6
env:
  base_controller: null
  # full torque: the paper scenario needs about +-95 N m on tau_v (damping at 1.4 m/s)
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
