name: ppo_lagrangian
seed: 0
total_timesteps: 3000000
n_envs: 6
batched: false
env:
  base_controller: null
  terminate_on_violation: false
  residual_limit:
  - 150.0
  - 50.0
  decimation: 20
  reward:
    error: 20.0
    barrier: 0.1
    trigger: 0.01
    effort: 0.001
    violation: 200.0
train_scenarios:
- {}
- param_spread: 0.2
- position_noise: 0.3
  heading_noise: 0.15
- disturbance_amplitude: 5.0
  disturbance_random: true
- leader: circle
- leader: figure_eight
world: null
ppo:
  learning_rate: 0.0003
  lr_schedule: linear
  n_steps: 256
  batch_size: 1024
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: null
  net_arch:
  - 64
  - 64
  activation: tanh
  log_std_init: -1.0
  zero_init_residual: false
  trigger_log_std_init: null
normalize:
  obs: true
  reward: true
  clip_obs: 10.0
  clip_reward: 10.0
eval:
  freq: 100000
  n_seeds: 4
  first_seed: 1000
  scenario: {}
  video_every: 0
checkpoint_freq: 500000
torch_threads: 1
device: cpu
progress_bar: false
