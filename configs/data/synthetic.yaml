# Synthetic demonstration from the project's generator (no files needed).
kind: synthetic
seed: 0
duration: 10.0
rate: 120.0
noise:
  position: 3.0e-4
  orientation_deg: 0.3
  force: 0.05
  moment: 0.005
friction: 0.3
