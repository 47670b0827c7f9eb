# Fit one model to one demonstration:  python experiments/fit_one.py model=planar fit=kinematic
defaults:
  - model: planar_relaxed
  - fit: wrench
  - data: synthetic
  - _self_
hydra:
  run:
    dir: outputs/fit_one/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/fit_one/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:job.num}
