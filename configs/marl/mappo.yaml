# MAPPO residual on the paper expert (TorchRL): python -m training.marl --config configs/marl/mappo.yaml
# Same env, training worlds, reward weights and PPO settings as configs/ppo_residual.yaml (SB3 shared
# PPO), so the two compare at one budget; `--algo ippo` (or configs/marl/ippo.yaml) swaps the critic.
# (MARL configs live in configs/marl/: every configs/*.yaml is a training.train TrainConfig.)
algo: mappo
name: mappo
seed: 0
total_timesteps: 1500000
# 4 teams per world, 64 steps per team: the 6144 agent steps per rollout of ppo_residual.yaml
# (6 copies x 4 followers x 256 steps) in a quarter of the sequential env calls
teams_per_scenario: 4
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
  n_steps: 64
  batch_size: 1024
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  net_arch: [64, 64]
  activation: tanh
  log_std_init: -2.5
normalize: {obs: true, reward: true, clip_obs: 10.0, clip_reward: 10.0}
checkpoint_freq: 500000
