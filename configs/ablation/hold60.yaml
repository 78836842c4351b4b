# Trigger-inflation ablation (issue 11), 1.5M agent steps each; docs/results/ablation/README.md.
# python -m training.train --config configs/ablation/hold60.yaml --total-timesteps 1500000 --out runs/ablation/hold60
name: abl_hold60
seed: 0
total_timesteps: 6000000
n_envs: 6
# a new procedural world (nmr_env.worlds) at every reset of every copy, training seeds only; the
# generator's default ranges, which the evaluation's held-out procedural set also uses
world:
  kind: procedural
env:
  base_controller: paper
  residual_limit: [100.0, 10.0]
  decimation: 60
  reward: {error: 20.0, barrier: 0.1, trigger: 0.01, effort: 0.001, violation: 200.0}
train_scenarios:
  - {}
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
