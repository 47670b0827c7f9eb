# Experiment 1 (paper Figs. 6, 8): fit error versus contiguous samples.
#   python experiments/fit_vs_samples.py [model.name=point_on_plane] [experiment=paper_fit_vs_samples]
defaults:
  - fit_vs_samples_schema
  - model: default
  - fit: both
  - data: synthetic
  - population: paper
  - hydra: default
  - _self_
  - optional experiment: null   # experiment/*.yaml override everything above
models: null          # e.g. [point_on_plane, planar]: several models in one process
n_samples: null       # one N per job (multirun); null: every N of sample_counts
sample_counts: [5, 10, 20, 40, 60, 90, 120, 180, 240, 360, 480, 600]
windows: 16           # random windows per (model, method, N), across all recordings
reference_stride: 4   # D_r scored on every 4th reference sample (300 of 1200)
seed: 0
figures: true
