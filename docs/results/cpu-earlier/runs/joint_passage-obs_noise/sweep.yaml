name: joint_passage-obs_noise
scenario: joint_passage
preset: fast
set:
  train.keep_checkpoints: 1
  train.iterations: 100
grid:
  model.name:
  - gppo
  - hetgppo
  env.obs_noise:
  - 0.0
  - 0.2
seeds:
- 0
runs:
- run_id: name=gppo,obs_noise=0.0,seed=0
  params:
    model.name: gppo
    env.obs_noise: 0.0
  seed: 0
- run_id: name=gppo,obs_noise=0.2,seed=0
  params:
    model.name: gppo
    env.obs_noise: 0.2
  seed: 0
- run_id: name=hetgppo,obs_noise=0.0,seed=0
  params:
    model.name: hetgppo
    env.obs_noise: 0.0
  seed: 0
- run_id: name=hetgppo,obs_noise=0.2,seed=0
  params:
    model.name: hetgppo
    env.obs_noise: 0.2
  seed: 0
