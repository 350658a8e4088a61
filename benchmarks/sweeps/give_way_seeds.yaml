# Issue 6 §1: give_way with the robot's own position as a node feature (today's defaults),
# fast preset, both models, more seeds. Seed 0 is the quick reproduction's run
# (`hetmarl reproduce ... --scale quick`, give_way); this file adds seeds 1 and 2.
#   hetmarl sweep benchmarks/sweeps/give_way_seeds.yaml --workers 1
#   python benchmarks/time_to_success.py runs/sweeps/give_way-seeds/* --success 0.9
name: give_way-seeds
scenario: give_way
preset: fast
set:
  train.iterations: 120
  train.update_threads: 1
grid:
  model.name: [hetgppo, gppo]
seeds: [1, 2]
