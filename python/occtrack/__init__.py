"""occtrack: occlusion-aware cooperative target tracking by a team of quadrotors.

Python bindings of the Rust library (docs/MODEL.md has the model and every default):

* :class:`Scenario` -- a validated scenario, from TOML, a file or a dict; ``with_setting``
  changes one setting by its dotted key.
* :func:`run_episode` -- one closed-loop episode: NumPy arrays per step and the summary.
* :func:`plan` -- one plan from a belief (the request and response of ``occtrack plan``).
* :func:`visibility` -- which measurements a team configuration gets.
* :func:`sweep` -- a parameter sweep (``occtrack sweep``), resumable, in shards;
  :func:`merge` joins shards.
* :func:`dask_sweep` -- the same sweep's shards on a ``dask.distributed`` cluster.

A bad setting raises :class:`SettingsError` (a ``ValueError``) whose message and ``field``
attribute name the setting. Long calls release the GIL and stop on Ctrl-C with
``KeyboardInterrupt``.
"""

import numpy as _numpy  # noqa: F401  (imported here, not at the first call that returns arrays)

from ._occtrack import Scenario, SettingsError, __version__, merge, plan, run_episode, sweep, visibility
from ._occtrack import merge as _merge
from .distributed import dask_sweep

__all__ = ["Scenario", "SettingsError", "run_episode", "plan", "sweep", "merge", "visibility", "dask_sweep", "__version__"]
