# Experiment 3 (paper Fig. 10): espresso-like composite demonstrations, end to end.
#   python experiments/situated.py [lift_cup_probability=0.5] [inference.null_share=0.8]
# Keys and defaults: cinfer_jax.studies.paper.SituatedStudyConfig (lift_cup_probability,
# piece_seconds, min_iou), its inference (InferenceConfig), selection, fit and metrics;
# models / kinematic_models: the candidates and those fitted kinematically.
defaults:
  - situated_schema
  - fit: default
  - data: synthetic
  - population: paper
  - hydra: default
  - _self_
  - optional experiment: null   # experiment/*.yaml override everything above
