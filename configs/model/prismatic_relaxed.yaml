name: prismatic_relaxed
