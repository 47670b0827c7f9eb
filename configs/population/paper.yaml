# The paper's study: the library's cinfer_jax.studies.Population defaults (nine
# demonstrators, two trials per constraint each).
{}
