name: give_way
scenario: give_way
preset: fast
set:
  train.keep_checkpoints: 1
  train.iterations: 100
  env.kwargs.agent_collision_penalty: 0.0
grid:
  model.name:
  - gppo
  - hetgppo
seeds:
- 0
runs:
- run_id: name=gppo,seed=0
  params:
    model.name: gppo
  seed: 0
- run_id: name=hetgppo,seed=0
  params:
    model.name: hetgppo
  seed: 0
