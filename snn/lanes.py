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

The functions here are the midpoint step of ``kernels.advance`` for one
lane, the same operations in the same order (the kernels built on them are
tested bit for bit against ``advance``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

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
    """Parameters (PARAM_NAMES order) of one cell at rest into lane ``base`` (offset of the lane in its group)."""
    for field, column in ((A, 0), (B, 1), (C, 2), (D, 3), (K, 5), (VR, 6), (VT, 7), (VP, 8), (VN, 9)):
        block[base + field * LANES] = params_row[column]
    block[base + INV_C * LANES] = 1.0 / params_row[4]
    block[base + INV_TAU * LANES] = 1.0 / params_row[10]
    block[base + FRAC * LANES] = 0.0
    block[base + state_set] = params_row[6]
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
def derivative_step(state, at, drive, block, o, lane, h):
    """``state`` (v mV, u pA, x, y) advanced by ``h`` ms with the slopes at ``at`` (vm, um, xm, ym).

    ``drive`` is (summed conductance nS, sum g Vn_pre + I_ext in nS mV + pA); ``o`` the group's offset.
    """
    v, u, x, y = state
    vm, um, xm, ym = at
    gx, gxv = drive
    vr = block[o + OVR + lane]
    inv_tau = block[o + OIT + lane]
    current = gxv - vm * gx
    return (v + h * (block[o + OK + lane] * (vm - vr) * (vm - block[o + OVT + lane]) - um + current)
            * block[o + OIC + lane],
            u + h * block[o + OA + lane] * (block[o + OB + lane] * (vm - vr) - um),
            x + h * ym * inv_tau,
            y - h * (ym + ym + xm) * inv_tau)  # fmt: skip


@njit(cache=True, inline="always")
def finish_spike(block, o, lane, old, new, drive, dt):
    """The spike rule within the step, as ``advance``: the state at the crossing of Vp (linear between ``old``
    and ``new``), reset, and the rest of the step from there with the conductance ``drive`` frozen at its
    half-step value. Returns the state at the end of the step and the fraction of the step at the spike."""
    real = block.dtype.type
    v0, u0, x0, y0 = old
    v1, u1, x1, y1 = new
    theta = (block[o + OVP + lane] - v0) / (v1 - v0)
    if theta < real(0.0):
        theta = real(0.0)
    reset = (block[o + OC + lane], u0 + theta * (u1 - u0) + block[o + OD + lane], x0 + theta * (x1 - x0),
             y0 + theta * (y1 - y0) + real(1.0))  # fmt: skip
    rest = (real(1.0) - theta) * dt
    mid = derivative_step(reset, reset, drive, block, o, lane, real(0.5) * rest)
    return derivative_step(reset, mid, drive, block, o, lane, rest), theta
