name: ppo_residual
seed: 0
total_timesteps: 6000000
n_envs: 6
batched: false
env:
  base_controller: paper
  residual_limit:
  - 100.0
  - 10.0
  decimation: 20
  reward:
    error: 20.0
    barrier: 0.1
    trigger: 0.01
    effort: 0.001
    violation: 200.0
    smoothness: 10.0
train_scenarios:
- {}
world:
  kind: procedural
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
  log_std_init: -2.5
  zero_init_residual: true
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
