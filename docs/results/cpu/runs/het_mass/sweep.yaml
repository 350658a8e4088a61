name: het_mass
scenario: het_mass
preset: fast
set:
  train.keep_checkpoints: 1
  train.iterations: 300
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
