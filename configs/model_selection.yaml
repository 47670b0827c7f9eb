# Experiment 2 (paper Fig. 9): model selection on 3.33 s segments.
#   python experiments/model_selection.py [population=small] [selection.thresholds.position=0.003]
# Keys and defaults: cinfer_jax.studies.paper.SelectionStudyConfig (models, segment_seconds,
# training_per_model, betas, gammas), its selection (thresholds, beta, gamma), fit and metrics.
defaults:
  - model_selection_schema
  - fit: default
  - data: synthetic
  - population: paper
  - hydra: default
  - _self_
  - optional experiment: null   # experiment/*.yaml override everything above
