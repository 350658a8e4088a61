# dico on het_mass at three SND targets (docs/heterogeneity.md, "dico: diversity as a target").
#   hetmarl sweep docs/results/heterogeneity/dico_targets.yaml --workers 1 --out runs/sweeps/dico_targets
name: dico_targets
scenario: het_mass
preset: fast
set:
  model.name: dico
  model.snd_tau: 0.1
  train.iterations: 15
  train.snd_every: 1
  train.update_threads: 1
grid:
  model.snd_target: [0.0, 0.5, 1.0]
