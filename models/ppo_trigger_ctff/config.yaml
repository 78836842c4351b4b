name: ppo_trigger_ctff
seed: 0
total_timesteps: 3000000
n_envs: 6
batched: false
env:
  trigger_action: true
  trigger_exponents:
  - -1.0
  - 2.0
  base_controller: computed_torque_ff
  residual_limit:
  - 10.0
  - 2.5
  decimation: 20
  reward:
    error: 20.0
    barrier: 0.1
    trigger: 0.01
    effort: 0.001
    violation: 200.0
train_scenarios:
- {}
- world:
    kind: procedural
    n_followers: 5
    parents:
    - 0
    - 1
    - 1
    - 2
    - 3
- world:
    kind: procedural
    n_followers: 6
    parents:
    - 0
    - 0
    - 1
    - 2
    - 3
    - 4
- world:
    kind: procedural
    n_followers: 7
    parents:
    - 0
    - 1
    - 1
    - 2
    - 2
    - 4
    - 5
- world: null
- world: null
  leader: figure_eight
world:
  kind: procedural
ppo:
  learning_rate: 0.0003
  lr_schedule: linear
  n_steps: 256
  batch_size: 1280
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  net_arch:
  - 64
  - 64
  activation: tanh
  log_std_init: -3.0
  zero_init_residual: true
  target_kl: null
  trigger_log_std_init: -1.0
normalize:
  obs: true
  reward: true
  clip_obs: 10.0
  clip_reward: 10.0
eval:
  freq: 100000
  n_seeds: 8
  first_seed: 1000
  scenario: {}
  validation: true
  video_every: 0
checkpoint_freq: 500000
torch_threads: 1
device: cpu
progress_bar: false
