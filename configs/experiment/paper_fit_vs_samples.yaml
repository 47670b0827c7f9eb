# @package _global_
# Experiment 1 at the paper's size, all eight models in one process (both figures):
#   python experiments/fit_vs_samples.py experiment=paper_fit_vs_samples
defaults:
  - override /fit: both
  - override /population: paper
models: [point_on_plane, planar_relaxed, planar, point_on_line, prismatic, prismatic_relaxed, axial, axial_relaxed]
sample_counts: [5, 10, 20, 40, 60, 90, 120, 180, 240, 360, 480, 600]
windows: 16
