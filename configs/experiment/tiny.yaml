# @package _global_
# CI size for any of the three scripts: one demonstrator, little fitting effort.
#   python experiments/<script>.py experiment=tiny
defaults:
  - override /population: small
population:
  demonstrators: 1
fit:
  restarts: 2
  irls_iterations: 2
