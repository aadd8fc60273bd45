"""The latch module's step for LANES modules at once: the batch classifier's kernel.

``advance`` applied to many latch modules (E1, E2, I; the synapses of
``circuits.latch``), each with its own parameters, fused so that one loop
over the modules does the whole step for all three cells: drive, half step,
drive at the half step, full step. The compiler vectorizes that loop (one
module per vector lane), and the midpoint values never leave the registers.
The rare in-step spike is finished afterwards, module by module, exactly as
``advance`` does it. In double precision every module gets bit for bit what
``advance`` computes for it alone (tested); in single precision (twice the
lanes per instruction, the classifier's default) the same operations rounded
to float32.

A lane block is one flat array: per cell, per field, LANES values (one per
module). The fields are two sets of state (v, u, x, y: the step reads one and
writes the other, which one alternating, so the state before the step is
still there for the spike fix-up), the parameters, 1/C, 1/tau and the spike
fraction; the last element says which state set is current. With the layout
fixed at compile time and offsets unsigned (a signed index gets numba's
negative-index wraparound, which turns vector loads into gathers) the
compiler can prove the loop free of aliasing.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from snn.circuits import latch

#: Modules advanced together.
LANES = 64
N_CELLS = 3
# Fields of a cell: state sets 0 and 1 (v, u, x, y), then the parameters, 1/C, 1/tau, the spike's fraction of the step.
_SET_FIELDS = 4
_A, _B, _C, _D, _K, _VR, _VT, _VP, _VN, _INV_C, _INV_TAU, _FRAC = range(8, 20)
N_FIELDS = 20
_PARAM_FIELDS = {"a": _A, "b": _B, "c": _C, "d": _D, "k": _K, "Vr": _VR, "Vt": _VT, "Vp": _VP, "Vn": _VN}
BLOCK_SIZE = N_CELLS * N_FIELDS * LANES + 1
_PARITY = BLOCK_SIZE - 1

_U = np.uint64
_NL = _U(LANES)
_CELL = _U(N_FIELDS * LANES)
_SET0, _SET1 = _U(0), _U(_SET_FIELDS * LANES)
_OU, _OX, _OY = (_U(f * LANES) for f in (1, 2, 3))
_OA, _OB, _OC, _OD, _OK, _OVR, _OVT, _OVP, _OVN, _OIC, _OIT, _OFRAC = (_U(f * LANES) for f in range(8, 20))


def _inputs() -> tuple[tuple[int, int, int, int], ...]:
    # Per postsynaptic cell its two synapses (index in the latch's CSC order, presynaptic cell), by presynaptic
    # cell as advance sums them. Taken from circuits.latch so that the kernel cannot drift from the circuit.
    colptr, rows, _ = latch().csc
    found: list[list[int]] = [[] for _ in range(N_CELLS)]
    for pre in range(N_CELLS):
        for p in range(colptr[pre], colptr[pre + 1]):
            found[rows[p]] += [p, pre]
    if [len(f) for f in found] != [4] * N_CELLS:
        raise AssertionError("latch_lanes assumes two inputs per cell of the latch")
    return tuple(tuple(f) for f in found)  # type: ignore[misc]


(_E1_P, _E1_J, _E1_Q, _E1_K), (_E2_P, _E2_J, _E2_Q, _E2_K), (_I_P, _I_J, _I_Q, _I_K) = _inputs()
N_SYNAPSES = 2 * N_CELLS


@njit(cache=True)
def new_block(dtype):
    """An empty lane block, its conductances (N_SYNAPSES * LANES, synapse p of lane l at p * LANES + l) and
    spike list. ``dtype`` np.float32 or np.float64."""
    return np.zeros(BLOCK_SIZE, dtype), np.zeros(N_SYNAPSES * LANES, dtype), np.zeros(N_CELLS * LANES, np.int64)


@njit(cache=True, inline="always")
def _current(block):
    return _SET0 if block[_PARITY] == 0 else _SET1


@njit(cache=True)
def state_at(block, cell, var):
    """Offset of lane 0 of state variable ``var`` (0 v, 1 u, 2 x, 3 y) of ``cell`` in the current state set."""
    return int(_U(cell) * _CELL + _current(block)) + var * LANES


@njit(cache=True)
def frac_at(cell):
    """Offset of lane 0 of the spike fraction (of the step) of ``cell``: valid for the cells of the spike list."""
    return cell * N_FIELDS * LANES + _FRAC * LANES


@njit(cache=True)
def load_lane(block, gdata, lane, params, g):
    """Put one module at rest into ``lane``: params (3, N_PARAMS) of E1, E2, I, g (N_SYNAPSES,) in nS."""
    for cell in range(N_CELLS):
        base = cell * N_FIELDS * LANES + lane
        row = params[cell]
        for field, value in ((_A, row[0]), (_B, row[1]), (_C, row[2]), (_D, row[3]), (_K, row[5]), (_VR, row[6]),
                             (_VT, row[7]), (_VP, row[8]), (_VN, row[9])):  # fmt: skip
            block[base + field * LANES] = value
        block[base + _INV_C * LANES] = 1.0 / row[4]
        block[base + _INV_TAU * LANES] = 1.0 / row[10]
        block[base + _FRAC * LANES] = 0.0
        state = state_at(block, cell, 0) + lane
        block[state] = row[6]
        for var in range(1, 4):
            block[state + var * LANES] = 0.0
    for p in range(N_SYNAPSES):
        gdata[p * LANES + lane] = g[p]


@njit(cache=True)
def spike_lane(block, cell, lane):
    """The spike rule of SPEC section 1 applied now to one cell of one lane (a forced spike)."""
    base = cell * N_FIELDS * LANES + lane
    state = state_at(block, cell, 0) + lane
    block[state] = block[base + _C * LANES]
    block[state + LANES] += block[base + _D * LANES]
    block[state + 3 * LANES] += 1


@njit(cache=True, inline="always")
def _load(block, s, lane):
    return block[s + lane], block[s + _OU + lane], block[s + _OX + lane], block[s + _OY + lane]


@njit(cache=True, inline="always")
def _drive(gdata, lane, p, xj, vnj, q, xk, vnk):
    # synaptic_drive for one cell: its two inputs (synapse p from a cell with x = xj, Vn = vnj mV; then q) in
    # presynaptic order.
    g = gdata[_U(p) * _NL + lane] * xj
    h = gdata[_U(q) * _NL + lane] * xk
    return g + h, g * vnj + h * vnk


@njit(cache=True, inline="always")
def _derivative_step(state, at, drive, block, o, lane, h):
    # state (v, u, x, y) advanced by h with the slopes at ``at`` (vm, um, xm, ym) under the synaptic drive
    # (gx nS, gxv nS mV), the arithmetic of advance (cell at offset o).
    v, u, x, y = state
    vm, um, xm, ym = at
    gx, gxv = drive
    vr = block[o + _OVR + lane]
    inv_tau = block[o + _OIT + lane]
    current = gxv - vm * gx
    return (v + h * (block[o + _OK + lane] * (vm - vr) * (vm - block[o + _OVT + lane]) - um + current)
            * block[o + _OIC + lane],
            u + h * block[o + _OA + lane] * (block[o + _OB + lane] * (vm - vr) - um),
            x + h * ym * inv_tau,
            y - h * (ym + ym + xm) * inv_tau)  # fmt: skip


@njit(cache=True, inline="always")
def _midpoint(block, gdata, cur, lane, half):
    # The state of all three cells of a lane, their half step and the drive at the half step.
    s0 = _load(block, cur, lane)
    s1 = _load(block, _CELL + cur, lane)
    s2 = _load(block, _CELL + _CELL + cur, lane)
    xs = (s0[2], s1[2], s2[2])
    vns = (block[_OVN + lane], block[_CELL + _OVN + lane], block[_CELL + _CELL + _OVN + lane])
    # Tuples indexed by module constants only: a variable index would compile to a switch, not a vector.
    d0 = _drive(gdata, lane, _E1_P, xs[_E1_J], vns[_E1_J], _E1_Q, xs[_E1_K], vns[_E1_K])
    d1 = _drive(gdata, lane, _E2_P, xs[_E2_J], vns[_E2_J], _E2_Q, xs[_E2_K], vns[_E2_K])
    d2 = _drive(gdata, lane, _I_P, xs[_I_J], vns[_I_J], _I_Q, xs[_I_K], vns[_I_K])
    m0 = _derivative_step(s0, s0, d0, block, _U(0), lane, half)
    m1 = _derivative_step(s1, s1, d1, block, _CELL, lane, half)
    m2 = _derivative_step(s2, s2, d2, block, _CELL + _CELL, lane, half)
    xs = (m0[2], m1[2], m2[2])
    d0 = _drive(gdata, lane, _E1_P, xs[_E1_J], vns[_E1_J], _E1_Q, xs[_E1_K], vns[_E1_K])
    d1 = _drive(gdata, lane, _E2_P, xs[_E2_J], vns[_E2_J], _E2_Q, xs[_E2_K], vns[_E2_K])
    d2 = _drive(gdata, lane, _I_P, xs[_I_J], vns[_I_J], _I_Q, xs[_I_K], vns[_I_K])
    return (s0, s1, s2), (m0, m1, m2), (d0, d1, d2)


@njit(cache=True, inline="always")
def _store(block, s, lane, state):
    block[s + lane] = state[0]
    block[s + _OU + lane] = state[1]
    block[s + _OX + lane] = state[2]
    block[s + _OY + lane] = state[3]


@njit(cache=True, inline="always")
def _step(block, gdata, dt, cur, nxt, events):
    real = block.dtype.type
    half = real(0.5) * dt
    crossings = 0
    for lane in range(_NL):
        s, m, d = _midpoint(block, gdata, cur, lane, half)
        # The three cells written out: a loop here would keep the compiler from vectorizing over lanes.
        new = _derivative_step(s[0], m[0], d[0], block, _U(0), lane, dt)
        _store(block, nxt, lane, new)
        crossings += 1 if new[0] >= block[_OVP + lane] else 0
        new = _derivative_step(s[1], m[1], d[1], block, _CELL, lane, dt)
        _store(block, _CELL + nxt, lane, new)
        crossings += 1 if new[0] >= block[_CELL + _OVP + lane] else 0
        new = _derivative_step(s[2], m[2], d[2], block, _CELL + _CELL, lane, dt)
        _store(block, _CELL + _CELL + nxt, lane, new)
        crossings += 1 if new[0] >= block[_CELL + _CELL + _OVP + lane] else 0
    if crossings == 0:
        return 0
    count = 0
    for lane in range(_NL):
        for cell in range(N_CELLS):
            o = _U(cell) * _CELL
            if block[o + nxt + lane] >= block[o + _OVP + lane]:
                _finish_spike(block, gdata, dt, cur, nxt, lane, cell, half)
                events[count] = cell * LANES + lane
                count += 1
    return count


@njit(cache=True, inline="always")
def _finish_spike(block, gdata, dt, cur, nxt, lane, cell, half):
    # As advance: the crossing, the spike rule, the rest of the step from the reset state, with this cell's
    # synaptic conductance frozen at its half-step value (recomputed here: the vector loop kept none).
    real = block.dtype.type
    _, _, drives = _midpoint(block, gdata, cur, lane, half)
    drive = drives[cell]
    o = _U(cell) * _CELL
    v0, u0, x0, y0 = _load(block, o + cur, lane)
    v1, u1, x1, y1 = _load(block, o + nxt, lane)
    theta = (block[o + _OVP + lane] - v0) / (v1 - v0)
    if theta < real(0.0):
        theta = real(0.0)
    reset = (block[o + _OC + lane], u0 + theta * (u1 - u0) + block[o + _OD + lane], x0 + theta * (x1 - x0),
             y0 + theta * (y1 - y0) + real(1.0))  # fmt: skip
    rest = (real(1.0) - theta) * dt
    mid = _derivative_step(reset, reset, drive, block, o, lane, real(0.5) * rest)
    _store(block, o + nxt, lane, _derivative_step(reset, mid, drive, block, o, lane, rest))
    block[o + _OFRAC + lane] = theta


@njit(cache=True)
def advance_latch_lanes(block, gdata, dt, events):
    """One step of ``dt`` ms for the LANES modules of a lane block; returns the number of spikes.

    The spikes are ``events[:count]``, each ``cell * LANES + lane``; a spiking
    cell's fraction of the step is at ``frac_at(cell) + lane``.
    """
    real = block.dtype.type  # every constant in the block's precision: a float64 one would promote the loop
    if block[_PARITY] == 0:
        count = _step(block, gdata, real(dt), _SET0, _SET1, events)
        block[_PARITY] = 1
    else:
        count = _step(block, gdata, real(dt), _SET1, _SET0, events)
        block[_PARITY] = 0
    return count
