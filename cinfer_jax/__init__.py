"""cinfer_jax: infer geometric constraints from pose and wrench demonstrations, in JAX.

Implements Subramani et al., "A Method for Constraint Inference Using Pose and Wrench
Measurements": eight constraint models, wrench-aware robust fitting, model selection and
segmentation.

**float64.**  Importing cinfer_jax enables JAX's 64-bit mode (``jax_enable_x64``): the
kinematic residuals are ~1e-4 m on coordinates of ~1 m, their squares ~1e-8, and BFGS
with a line search on such objectives is unreliable in float32.

**XLA:CPU without the new fusion emitters.**  Unless ``XLA_FLAGS`` already names it,
importing cinfer_jax adds ``--xla_cpu_use_fusion_emitters=false`` (before JAX starts its
CPU backend).  Measured on the fitting programs: compilation ~35 % faster (a cold
``select`` of eight models 107 s -> 72 s on 2 cores), a third of the memory maps per
executable (each XLA:CPU kernel maps its own pages; ~16,700 maps -> ~5,000 for those
eight programs, against the kernel's limit of 65,530 per process), run times within
10 %, results equal within solver tolerance.

**XLA:CPU without YNNPACK fusions.**  Likewise ``--xla_cpu_experimental_ynn_fusion_type=``
(empty: none).  jaxlib 0.10.2 (and 0.11.0) send dots and reductions to YNNPACK by
default, where an out-of-bounds buffer in its scheduler (slinky) crashes or hangs a
program, depending on the CPU and on memory contents (jax-ml/jax issues 39257, 40412;
fixed upstream after 0.11.0).  Our fitting programs held ~300 such fusions, and twice in
CI (never reproduced here, where the same executable finished) the 1024-sample screw
fitting program never returned.  Measured without them: warm and cold fits within this
machine's run-to-run noise (planar, 27 recordings: warm 26-27 s vs 27-33 s).

Set either flag yourself to choose otherwise; both take effect only if cinfer_jax is
imported before JAX starts its CPU backend.

Quaternions are scalar-first ``(w, x, y, z)``, world-from-body, everywhere.
"""

import os

for _flag, _value in (("xla_cpu_use_fusion_emitters", "false"), ("xla_cpu_experimental_ynn_fusion_type", "")):
    if _flag not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" --{_flag}={_value}").strip()
del _flag, _value

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from cinfer_jax.data import Demonstration, DemonstrationError  # noqa: E402
from cinfer_jax.fitting import FitConfig, FitError, FitResult, fit  # noqa: E402
from cinfer_jax.io import load_csv, save_csv  # noqa: E402
from cinfer_jax.bags import list_topics, load_bag  # noqa: E402
from cinfer_jax.models import (  # noqa: E402
    ConstraintModel, Param, UnknownModelError, get_model, list_models, register_model)
from cinfer_jax.segmentation import Inference, InferenceConfig, infer  # noqa: E402
from cinfer_jax.selection import Selection, SelectionConfig, select  # noqa: E402

__version__ = "0.1.0"

__all__ = ["Demonstration", "DemonstrationError", "FitConfig", "FitError", "FitResult", "fit", "load_csv", "load_bag", "list_topics",
           "save_csv", "ConstraintModel", "Param", "UnknownModelError", "get_model", "list_models",
           "register_model", "Inference", "InferenceConfig", "infer", "Selection", "SelectionConfig", "select",
           "__version__"]
