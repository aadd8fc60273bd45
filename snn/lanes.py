"""Lane blocks: the layout in which the compiler vectorizes ``advance``'s arithmetic, and that arithmetic.

A group is LANES cells side by side (one per vector lane: the same cell of
64 latch modules in ``latch_lanes``, or the cells of one network in
``kernels.run``). Each field of a group is LANES consecutive values: two
sets of state (v, u, x, y; a step reads one and writes the other, which one
alternating, so that the state before the step is still there when a spike
is finished within the step), the parameters, 1/C, 1/tau and the spike's
fraction of the step. With the layout fixed at compile time every field is
a known distance from the others, so the compiler can prove a loop over
lanes free of aliasing; offsets are unsigned because a signed index gets
numba's negative-index wraparound, which turns vector loads into gathers.

The arithmetic is ``snn.midpoint``'s, as in ``kernels.advance``: the
functions here only load a lane's state and parameters in its shape.
"""

from __future__ import annotations

import numpy as np

from snn.cells import PARAM
from snn.jit import njit

LANES = 64
# Fields: state sets 0 and 1 (v, u, x, y), the parameters, 1/C, 1/tau, the spike's fraction of the step.
A, B, C, D, K, VR, VT, VP, VN, INV_C, INV_TAU, FRAC = range(8, 20)
N_FIELDS = 20

U = np.uint64
NL = U(LANES)
GROUP = U(N_FIELDS * LANES)
SET0, SET1 = U(0), U(4 * LANES)
OU, OX, OY = (U(f * LANES) for f in (1, 2, 3))
OA, OB, OC, OD, OK, OVR, OVT, OVP, OVN, OIC, OIT, OFRAC = (U(f * LANES) for f in range(8, 20))


@njit(cache=True)
def put_cell(block, base, params_row, state_set):
    """Parameters (a row of ``Param`` columns) of one cell at rest into lane ``base`` (its offset in its group)."""
    for field, column in (
        (A, PARAM.A),
        (B, PARAM.B),
        (C, PARAM.C),
        (D, PARAM.D),
        (K, PARAM.K),
        (VR, PARAM.VR),
        (VT, PARAM.VT),
        (VP, PARAM.VP),
        (VN, PARAM.VN),
    ):
        block[base + field * LANES] = params_row[column]
    block[base + INV_C * LANES] = 1.0 / params_row[PARAM.CAP]
    block[base + INV_TAU * LANES] = 1.0 / params_row[PARAM.TAU]
    block[base + FRAC * LANES] = 0.0
    block[base + state_set] = params_row[PARAM.VR]
    for var in range(1, 4):
        block[base + state_set + var * LANES] = 0.0


@njit(cache=True, inline="always")
def load_state(block, s, lane):
    """(v, u, x, y) of ``lane`` from the state set at offset ``s``."""
    return block[s + lane], block[s + OU + lane], block[s + OX + lane], block[s + OY + lane]


@njit(cache=True, inline="always")
def store_state(block, s, lane, state):
    """(v, u, x, y) into ``lane`` of the state set at offset ``s``."""
    block[s + lane] = state[0]
    block[s + OU + lane] = state[1]
    block[s + OX + lane] = state[2]
    block[s + OY + lane] = state[3]


@njit(cache=True, inline="always")
def cell_of(block, o, lane):
    """The cell tuple of ``snn.midpoint`` (a, b, k, Vr, Vt, 1/C, 1/tau) of ``lane`` in the group at offset ``o``."""
    return (
        block[o + OA + lane],
        block[o + OB + lane],
        block[o + OK + lane],
        block[o + OVR + lane],
        block[o + OVT + lane],
        block[o + OIC + lane],
        block[o + OIT + lane],
    )


@njit(cache=True, inline="always")
def spike_of(block, o, lane):
    """The spike tuple of ``snn.midpoint`` (c, d, Vp) of ``lane`` in the group at offset ``o``."""
    return block[o + OC + lane], block[o + OD + lane], block[o + OVP + lane]
