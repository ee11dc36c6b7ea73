"""d2coplan: learned decentralized multi-robot coverage planning (D2CoPlan)."""

import os as _os

# Before torch loads libgomp, which reads it once: idle OpenMP threads sleep instead of spinning.
# Spinning threads fight over the cores on a loaded machine: at load 6-9 on 2 cores a 10-step
# epoch with 2 torch threads took 6-58 s spinning and 0.5-1.2 s passive (issue 20). A value the
# user set wins; a process that imported torch before d2coplan keeps libgomp's default.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
