"""smartweldd: kinesthetic weld-seam teaching for the ABB GoFa."""

import os

# The numeric pipeline solves many tiny (6x6 ... 50x50) systems. OpenBLAS threads make those slower, and much
# slower on a loaded 2-core cell PC (a 10 min extraction went from 0.6 s to 5 s at load 3), so one thread
# unless the integrator says otherwise. Must run before numpy is imported, hence here.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
