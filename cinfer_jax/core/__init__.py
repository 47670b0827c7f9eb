"""Layer 1, the math every other layer uses; imports nothing else of cinfer_jax.

* :mod:`~cinfer_jax.core.geometry`: rotations, quaternions (scalar-first ``(w, x, y, z)``,
  world-from-body), NaN-safe norms and directions.
* :mod:`~cinfer_jax.core.linalg`: small dense solves that stay finite on rank-deficient data.
* :mod:`~cinfer_jax.core.friction`: the friction laws of Appendix A and the rest gate.
* :mod:`~cinfer_jax.core.jacobians`: ``Phi_r``, ``Phi_pi`` of a constraint by ``jax.jacfwd``
  and the virtual-work multipliers (Section IV).
* :mod:`~cinfer_jax.core.progress`: progress on stderr (tqdm bars on a terminal).
"""
