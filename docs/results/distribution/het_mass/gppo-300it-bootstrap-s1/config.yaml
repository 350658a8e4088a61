env:
  scenario: het_mass
  kwargs: {}
  max_steps: 200
  obs_noise: 0.0
  vel_noise: 0.0
  comm_range: null
  pos_slice:
  - 0
  - 2
  vel_slice:
  - 2
  - 4
  pos_node_feature: false
model:
  name: gppo
  hidden: 128
  encoder_layers: 1
  message_layers: 1
  edge_layers: 1
  edge_hidden: 32
  head_layers: 1
  activation: relu
  aggregation: sum
  neighbours: auto
  max_neighbours: 8
  init_std: 1.0
  policy_init_gain: 0.577
  distribution: tanh_normal
  critic: separate
  value_norm: true
  snd_target: -1.0
  snd_tau: 0.01
  snd_on: policy
ppo:
  batch_size: 12000
  rollout_steps: null
  segment_episodes: 1
  minibatch_size: 4000
  epochs: 8
  lr: 0.001
  clip: 0.2
  gamma: 0.99
  gae_lambda: 0.9
  time_limit: bootstrap
  entropy_coeff: 0.0
  mean_penalty: 0.0
  kl_coeff: 0.01
  kl_target: 0.01
  vf_coeff: 1.0
  max_grad_norm: 1.0
train:
  iterations: 300
  seed: 1
  device: auto
  threads: 1
  update_threads: 1
  precision: bf16
  compile: false
  checkpoint_every: 10
  keep_checkpoints: 1
  checkpoint_seconds: 60.0
  curriculum: none
  wandb: null
  snd_every: 0
  stop_at_success: null
preset: fast
