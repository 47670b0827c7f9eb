# Synthetic demonstration from the project's generator (no files needed).  Options and
# defaults: cinfer_jax.synthetic.generator.SyntheticConfig, e.g. data.duration=5 data.noise.force=0.1.
kind: synthetic
