"""cinfer_jax: infer geometric constraints from pose and wrench demonstrations, in JAX.

Implements Subramani et al., "A Method for Constraint Inference Using Pose and Wrench
Measurements": eight constraint models, wrench-aware robust fitting, model selection and
segmentation.

**float64.**  Importing cinfer_jax enables JAX's 64-bit mode (``jax_enable_x64``): the
kinematic residuals are ~1e-4 m on coordinates of ~1 m, their squares ~1e-8, and BFGS
with a line search on such objectives is unreliable in float32.

**XLA:CPU without the new fusion emitters.**  Unless ``XLA_FLAGS`` already names it,
importing cinfer_jax adds ``--xla_cpu_use_fusion_emitters=false`` (before JAX starts its
CPU backend).  Why: the fitting programs then compile faster and map far fewer memory
pages per executable (each XLA:CPU kernel maps its own pages, against the kernel's limit
of 65,530 maps per process), at about the same run time and with results equal within
solver tolerance (figures: benchmarks/README.md, cinfer_jax).  Set the flag yourself to
choose otherwise.

Quaternions are scalar-first ``(w, x, y, z)``, world-from-body, everywhere.

**Layers**, each importing only from those below it (an ``import-linter`` contract in
``pyproject.toml``, run by ``tests/test_architecture.py``)::

    cli                                  the ``cinfer`` command
    plotting | testing | studies | export figures, check_model, the paper's experiments, URDF / task frames
    inference                            metrics, selection, segmentation (Section VII)
    fitting                              objectives, solvers, IRLS, uncertainty (V-VI)
    synthetic                            the project's generator
    models                               the registry, one file per constraint (III)
    data                                 recordings, readers, velocities, noise
    jit                                  compiled programs and their cache
    core                                 geometry, linear algebra, friction, Jacobians
"""

import os

if "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false").strip()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from cinfer_jax._version import __version__  # noqa: E402
from cinfer_jax.core import friction  # noqa: E402  (model files name their friction law: cj.friction.point_contact)
from cinfer_jax.data.bags import list_topics, load_bag  # noqa: E402
from cinfer_jax.data.demonstration import Demonstration, DemonstrationError  # noqa: E402
from cinfer_jax.data.io import load_csv, save_csv  # noqa: E402
from cinfer_jax.data.load import load  # noqa: E402
from cinfer_jax.fitting.api import fit  # noqa: E402
from cinfer_jax.fitting.config import FitConfig, FitError  # noqa: E402
from cinfer_jax.fitting.results import FitResult  # noqa: E402
from cinfer_jax.inference.segmentation import Inference, InferenceConfig, infer, infer_many  # noqa: E402
from cinfer_jax.inference.selection import Selection, SelectionConfig, select, select_many  # noqa: E402
from cinfer_jax.models import ConstraintModel, Param, UnknownModelError, get_model, list_models, register_model  # noqa: E402
from cinfer_jax.export import task_frame, to_urdf, write_task_frame, write_urdf  # noqa: E402

__all__ = ["friction", "Demonstration", "DemonstrationError", "FitConfig", "FitError", "FitResult", "fit", "load", "load_csv", "load_bag", "list_topics",
           "save_csv", "ConstraintModel", "Param", "UnknownModelError", "get_model", "list_models",
           "register_model", "Inference", "InferenceConfig", "infer", "infer_many", "Selection", "SelectionConfig", "select",
           "select_many", "to_urdf", "write_urdf", "task_frame", "write_task_frame",
           "__version__"]
