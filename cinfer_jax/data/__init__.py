"""Layer 3, recordings: what a demonstration is and how it is read, cleaned and summarised.

* :mod:`~cinfer_jax.data.load`: :func:`load`, the one reader the API and the CLI use.
* :mod:`~cinfer_jax.data.demonstration`: :class:`Demonstration` (poses, wrenches, velocities).
* :mod:`~cinfer_jax.data.io` (CSV), :mod:`~cinfer_jax.data.bags` (ROS 1 / ROS 2 / MCAP by
  ``rosbags``), :mod:`~cinfer_jax.data.streams` (two clocks aligned),
  :mod:`~cinfer_jax.data.sensor` (an offset F/T sensor and a tool's weight).
* :mod:`~cinfer_jax.data.velocity`: Savitzky-Golay twists and the smoothing window.
* :mod:`~cinfer_jax.data.noise`: the per-axis noise estimate and the ``max(constant,
  multiple x sigma)`` rule (:func:`~cinfer_jax.data.noise.floored`) every scale follows.
* :mod:`~cinfer_jax.data.batch`: :class:`~cinfer_jax.data.batch.SampleBatch`, the padded
  arrays a fitting program takes.
"""

from cinfer_jax.data.bags import list_topics, load_bag
from cinfer_jax.data.demonstration import Demonstration, DemonstrationError
from cinfer_jax.data.io import load_csv, save_csv
from cinfer_jax.data.load import LoadOptionError, load
from cinfer_jax.data.sensor import SensorSetup

__all__ = ["Demonstration", "DemonstrationError", "load", "LoadOptionError", "SensorSetup", "load_csv", "save_csv",
           "list_topics", "load_bag"]
