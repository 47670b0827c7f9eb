# @package _global_
# Experiment 3 at the paper's size: 18 espresso demonstrations, a third with the cup lifted.
#   python experiments/situated.py experiment=paper_situated
defaults:
  - override /population: paper
lift_cup_probability: 0.3333333333333333
