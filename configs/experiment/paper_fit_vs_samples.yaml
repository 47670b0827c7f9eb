# @package _global_
# Experiment 1 at the paper's size, all eight models in one process (both figures):
#   python experiments/fit_vs_samples.py experiment=paper_fit_vs_samples
# Sample counts, windows, methods (both) and population: the library's defaults, the paper's.
defaults:
  - override /population: paper
models: [point_on_plane, planar_relaxed, planar, point_on_line, prismatic, prismatic_relaxed, axial, axial_relaxed]
