# PPO residual with a learned trigger on the strongest classical base (issue 19 item 2):
# computed_torque_ff, whose relative-trigger sweep makes most of the classical front at low event
# counts, with threshold exponents from 10**-1 to 10**2 (trigger_exponents: the front's good points
# lie 20-100 times above the paper's lambda), on the union of procedural chains, procedural trees of
# 5-7 followers (a copy's own world) and two named fixed worlds; best/ chosen on validation worlds.
# Three training seeds: python -m training.train --config ppo_trigger_ctff --seed S --out runs/ppo_trigger_ctff_sS
name: ppo_trigger_ctff
seed: 0
total_timesteps: 3000000
n_envs: 6
world:
  kind: procedural
env:
  trigger_action: true
  trigger_exponents: [-1.0, 2.0]
  base_controller: computed_torque_ff
  residual_limit: [10.0, 2.5]
  decimation: 20
  reward: {error: 20.0, barrier: 0.1, trigger: 0.01, effort: 0.001, violation: 200.0}
train_scenarios:
  - {}
  - {world: {kind: procedural, n_followers: 5, parents: [0, 1, 1, 2, 3]}}
  - {world: {kind: procedural, n_followers: 6, parents: [0, 0, 1, 2, 3, 4]}}
  - {world: {kind: procedural, n_followers: 7, parents: [0, 1, 1, 2, 2, 4, 5]}}
  - {world: null}
  - {world: null, leader: figure_eight}
ppo:
  learning_rate: 3.0e-4
  lr_schedule: linear
  n_steps: 256
  batch_size: 1280
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  net_arch: [64, 64]
  log_std_init: -3.0
  zero_init_residual: true
  trigger_log_std_init: -1.0
eval:
  freq: 100000
  n_seeds: 8
  validation: true
checkpoint_freq: 500000
