# The paper's study: the library's cinfer_jax.studies.paper.Population defaults (nine
# demonstrators, two trials per constraint each).
{}
