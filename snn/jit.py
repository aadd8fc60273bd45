"""numba's ``njit`` and ``prange``, or plain-Python stand-ins in a process that runs the loop's kernels compiled
ahead of time (``snn.aot``).

The real-time loop's process alone sets ``CPGBOT_AHEAD_OF_TIME_PROCESS=1`` before it imports the model, when the
compiled kernels are current: it then never loads numba and LLVM (about 120 MB), and the few functions it calls
outside the compiled two run as Python (at start-up, never per step).
"""

from __future__ import annotations

import os

#: This process steps the model with the kernels compiled ahead of time.
AHEAD_OF_TIME = os.environ.get("CPGBOT_AHEAD_OF_TIME_PROCESS") == "1"

if AHEAD_OF_TIME:

    def njit(*args, **kwargs):
        """The function itself: ``@njit`` and ``@njit(cache=True)`` alike."""
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]
        return lambda function: function

    prange = range
else:
    from numba import njit, prange  # noqa: F401  (re-exported)
