name: planar_relaxed
