# docs/give_way_plateau.md: the one lever that moved a stuck HetGPPO team (over 10 iterations of
# one seed) was ppo.mean_penalty, a loss term on the squared pre-squash action mean whose
# gradient does not vanish at the tanh bound. These are full trainings with it, today's
# defaults otherwise, fast preset, three seeds, for comparison with give_way_seeds.yaml and
# the quick reproduction's seed 0. The runs reported in docs/give_way_plateau.md were made with
# `hetmarl train` and these settings, one command per seed, not through this file.
#   hetmarl sweep benchmarks/sweeps/give_way_mean_penalty.yaml --workers 2
#   python benchmarks/time_to_success.py runs/sweeps/give_way-mean_penalty/*
name: give_way-mean_penalty
scenario: give_way
preset: fast
set:
  model.name: hetgppo
  train.iterations: 120
  train.update_threads: 1
grid:
  ppo.mean_penalty: [0.01]
seeds: [0, 1, 2]
