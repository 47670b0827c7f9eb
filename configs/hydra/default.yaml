# Run and sweep directories: outputs/<experiment script>/<date>, multirun/<...>/<date>/<job>.
run:
  dir: outputs/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: multirun/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}_${hydra.job.override_dirname}
job:
  chdir: false
# JAX logs at INFO that it found no TPU ("Unable to initialize backend 'tpu'") on every
# machine without one; its warnings still show.
job_logging:
  loggers:
    jax._src.xla_bridge:
      level: WARNING
