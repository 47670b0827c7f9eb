name: axial_relaxed
