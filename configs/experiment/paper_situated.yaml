# @package _global_
# Experiment 3 at the paper's size: 18 espresso demonstrations, a third with the cup lifted.
#   python experiments/situated.py experiment=paper_situated
# Lifted-cup share, candidates and methods: the library's defaults, the paper's.
defaults:
  - override /population: paper
