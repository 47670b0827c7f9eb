# Experiment 1 (paper Figs. 6, 8): fit error versus contiguous samples.
#   python experiments/fit_vs_samples.py [model.name=point_on_plane] [experiment=paper_fit_vs_samples]
# Keys and defaults: cinfer_jax.studies.sweep.SweepConfig (sample_counts, windows, reference_stride,
# seed), fit (FitConfig; fit.method=both compares kinematic and wrench), metrics (MetricConfig),
# population, data; models: several models in one process, n_samples: one N (a multirun job).
defaults:
  - fit_vs_samples_schema
  - model: default
  - fit: default
  - data: synthetic
  - population: paper
  - hydra: default
  - _self_
  - optional experiment: null   # experiment/*.yaml override everything above
