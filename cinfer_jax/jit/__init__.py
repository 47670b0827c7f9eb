"""Layer 2, compiled programs: :mod:`~cinfer_jax.jit.programs` owns every jitted program
(an in-memory LRU keyed by function and static values, a guard on the process's memory
maps, ``jax.export`` persistence across processes, XLA options).  Imports only ``core``;
a value that names itself across processes (a constraint model) does so through its
``program_key``, so this layer knows no model.
"""
