"""The numerical core: numba kernels of the CPG network (SPEC section 1).

Pure array-in/array-out functions. Every path (robot loop, offline
simulation, batch analysis) calls ``advance``; ``run`` and ``run_batch`` loop
over it inside compiled code. The method is the explicit midpoint rule with a
fixed step ``dt`` (ms). A spike is detected when ``v`` reaches ``Vp`` at the
end of a step; its time inside the step is found by linear interpolation, the
reset is applied there and the rest of the step is integrated from the reset
state. This keeps spike phases accurate to well under a step.

Shapes: ``n`` cells, ``nnz`` synapses in the compressed-column form of ``G``
(``colptr``, ``rows``, ``gdata`` in nS: ``Network.csc``), ``params`` of shape (n, N_PARAMS) with columns
in ``snn.cells.PARAM_NAMES`` order; ``work`` (N_WORK, n) is scratch whose
rows 6 and 7 hold 1/C and 1/tau (``prepare_work``).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

# Column numbers of the parameter array (snn.cells.PARAM_NAMES).
_A, _B, _C, _D, _CAP, _K, _VR, _VT, _VP, _VN, _TAU = range(11)
N_WORK = 8


@njit(cache=True)
def prepare_work(params, work):
    """Fill rows 6 and 7 of ``work`` with 1/C (1/pF) and 1/tau (1/ms): divisions dominate a step otherwise."""
    for i in range(params.shape[0]):
        work[6, i] = 1.0 / params[i, _CAP]
        work[7, i] = 1.0 / params[i, _TAU]


@njit(cache=True, inline="always")
def synaptic_drive(colptr, rows, gdata, params, x, work, row_x):
    """Into work[0] the summed synaptic conductance (nS) and into work[1] sum g x Vn_pre (nS mV) per cell.

    ``G`` comes by presynaptic column (CSC: ``colptr``, ``rows``, ``gdata``), so
    a silent cell (x exactly 0) costs one test however many synapses it makes.
    Each cell's inputs are summed in increasing presynaptic order. ``x`` is
    read from ``work[row_x]`` when ``row_x >= 0``, else from the ``x`` array.
    """
    n = colptr.shape[0] - 1
    for i in range(n):
        work[0, i] = 0.0
        work[1, i] = 0.0
    for j in range(n):
        xj = work[row_x, j] if row_x >= 0 else x[j]
        if xj == 0.0:
            continue
        vn = params[j, _VN]
        for p in range(colptr[j], colptr[j + 1]):
            i = rows[p]
            g = gdata[p] * xj
            work[0, i] += g
            work[1, i] += g * vn


@njit(cache=True, inline="always")
def advance(v, u, x, y, params, colptr, rows, gdata, i_ext, dt, work, spiked, spike_frac):
    """Advance the state (v mV, u pA, x, y) by one step of ``dt`` ms in place.

    ``i_ext`` (pA, shape (n,)) is held constant over the step; ``work`` must
    have been filled by ``prepare_work`` for these ``params``. On return
    ``spiked[i]`` says whether cell i spiked during the step and
    ``spike_frac[i]`` at which fraction of the step. Returns the spike count.
    """
    # Rows of work, indexed in place (row views would cost reference counting every step):
    # 0 gx, 1 gxv, 2 v_half, 3 u_half, 4 x_half, 5 y_half, and from prepare_work 6 = 1/C, 7 = 1/tau.
    n = v.shape[0]
    half = 0.5 * dt
    synaptic_drive(colptr, rows, gdata, params, x, work, -1)
    for i in range(n):
        if (x[i] == 0.0 and y[i] == 0.0 and u[i] == 0.0 and v[i] == params[i, _VR] and i_ext[i] == 0.0
                and work[0, i] == 0.0):  # fmt: skip
            # Exactly at rest with no input: the half step changes nothing.
            work[2, i] = v[i]
            work[3, i] = 0.0
            work[4, i] = 0.0
            work[5, i] = 0.0
            continue
        a = params[i, _A]
        b = params[i, _B]
        inv_cap = work[6, i]
        k = params[i, _K]
        vr = params[i, _VR]
        vt = params[i, _VT]
        inv_tau = work[7, i]
        vi = v[i]
        ui = u[i]
        current = work[1, i] - vi * work[0, i] + i_ext[i]
        work[2, i] = vi + half * (k * (vi - vr) * (vi - vt) - ui + current) * inv_cap
        work[3, i] = ui + half * a * (b * (vi - vr) - ui)
        work[4, i] = x[i] + half * y[i] * inv_tau
        work[5, i] = y[i] - half * (2.0 * y[i] + x[i]) * inv_tau
    synaptic_drive(colptr, rows, gdata, params, x, work, 4)
    n_spikes = 0
    for i in range(n):
        if (x[i] == 0.0 and y[i] == 0.0 and u[i] == 0.0 and v[i] == params[i, _VR] and i_ext[i] == 0.0
                and work[0, i] == 0.0 and work[2, i] == v[i]):  # fmt: skip
            # Exactly at rest with no input over the whole step: nothing changes.
            spiked[i] = False
            spike_frac[i] = 0.0
            continue
        a = params[i, _A]
        b = params[i, _B]
        inv_cap = work[6, i]
        k = params[i, _K]
        vr = params[i, _VR]
        vt = params[i, _VT]
        vp = params[i, _VP]
        inv_tau = work[7, i]
        vm = work[2, i]
        um = work[3, i]
        gx = work[0, i]
        gxv = work[1, i]
        current = gxv - vm * gx + i_ext[i]
        v0 = v[i]
        u0 = u[i]
        x0 = x[i]
        y0 = y[i]
        v1 = v0 + dt * (k * (vm - vr) * (vm - vt) - um + current) * inv_cap
        u1 = u0 + dt * a * (b * (vm - vr) - um)
        x1 = x0 + dt * work[5, i] * inv_tau
        y1 = y0 - dt * (2.0 * work[5, i] + work[4, i]) * inv_tau
        if v1 >= vp:
            theta = (vp - v0) / (v1 - v0)
            if theta < 0.0:
                theta = 0.0
            # State at the crossing, then the spike rule of SPEC section 1.
            vs = params[i, _C]
            us = u0 + theta * (u1 - u0) + params[i, _D]
            xs = x0 + theta * (x1 - x0)
            ys = y0 + theta * (y1 - y0) + 1.0
            # The rest of the step from the reset state, with this cell's
            # synaptic conductance frozen at its midpoint value.
            rest = (1.0 - theta) * dt
            hr = 0.5 * rest
            cur = gxv - vs * gx + i_ext[i]
            vq = vs + hr * (k * (vs - vr) * (vs - vt) - us + cur) * inv_cap
            uq = us + hr * a * (b * (vs - vr) - us)
            xq = xs + hr * ys * inv_tau
            yq = ys - hr * (2.0 * ys + xs) * inv_tau
            cur = gxv - vq * gx + i_ext[i]
            v1 = vs + rest * (k * (vq - vr) * (vq - vt) - uq + cur) * inv_cap
            u1 = us + rest * a * (b * (vq - vr) - uq)
            x1 = xs + rest * yq * inv_tau
            y1 = ys - rest * (2.0 * yq + xq) * inv_tau
            spiked[i] = True
            spike_frac[i] = theta
            n_spikes += 1
        else:
            spiked[i] = False
            spike_frac[i] = 0.0
        v[i] = v1
        u[i] = u1
        x[i] = x1
        y[i] = y1
    return n_spikes


#: Copies of one topology advanced in lockstep by ``advance_lanes`` (the compiler vectorizes over them).
LANES = 64
# A lane block is one flat float64 array: for each cell, for each field, LANES values (one per copy). Fields
# are the state, the midpoint scratch, 1/C and 1/tau, the spike flag and fraction, then the parameters in
# PARAM_NAMES order. With LANES and the field count fixed at compile time, every field of a cell lies a known
# distance from the others, so the compiler can prove the loops over lanes free of aliasing and vectorize
# them. Inside the kernel offsets are unsigned: a signed index gets numba's negative-index wraparound, which
# turns each contiguous vector load into a gather.
LANE_V, LANE_U, LANE_X, LANE_Y = 0, 1, 2, 3
_L_VM, _L_UM, _L_XM, _L_YM, _L_INV_C, _L_INV_TAU = range(4, 10)
LANE_FRAC = 10
_L_PARAMS = 11
LANE_FIELDS = _L_PARAMS + 11
_U = np.uint64
# Unsigned offsets (values) of each field from its cell's first value, and of each parameter from the first.
_V, _U_, _X, _Y, _VM, _UM, _XM, _YM, _INV_C, _INV_TAU, _FRAC = (_U(f * LANES) for f in range(_L_PARAMS))
_P, _PA, _PB, _PC, _PD, _PK, _PVR, _PVT, _PVP, _PVN = (
    _U(f * LANES) for f in (_L_PARAMS, _A, _B, _C, _D, _K, _VR, _VT, _VP, _VN)
)
_NL = _U(LANES)


@njit(cache=True, inline="always")
def lane_at(cell, field):
    """Offset of lane 0 of (cell, field) in a lane block: the value of lane l is ``block[lane_at(cell, field) + l]``."""
    return (cell * LANE_FIELDS + field) * LANES


@njit(cache=True, inline="always")
def _cell_at(cell):
    return _U(cell) * _U(LANE_FIELDS * LANES)


@njit(cache=True)
def new_lanes(n, dtype):
    """An empty lane block for ``n`` cells (fill each lane with ``load_lane``), its synaptic scratch, its spike list.

    ``dtype`` np.float64, or np.float32 for twice the lanes per vector instruction.
    """
    return np.zeros(n * LANE_FIELDS * LANES, dtype), np.zeros(2 * n * LANES, dtype), np.zeros(n * LANES, np.int64)


@njit(cache=True)
def load_lane(block, lane, params):
    """Put one copy (params (n, N_PARAMS)) at rest into ``lane``: v = Vr, u = x = y = 0."""
    for i in range(params.shape[0]):
        for j in range(params.shape[1]):
            block[lane_at(i, _L_PARAMS + j) + lane] = params[i, j]
        block[lane_at(i, _L_INV_C) + lane] = 1.0 / params[i, _CAP]
        block[lane_at(i, _L_INV_TAU) + lane] = 1.0 / params[i, _TAU]
        block[lane_at(i, LANE_V) + lane] = params[i, _VR]
        for field in (LANE_U, LANE_X, LANE_Y, LANE_FRAC):
            block[lane_at(i, field) + lane] = 0.0


@njit(cache=True)
def spike_lane(block, cell, lane):
    """The spike rule of SPEC section 1 applied now to one cell of one lane (a forced spike)."""
    block[lane_at(cell, LANE_V) + lane] = block[lane_at(cell, _L_PARAMS + _C) + lane]
    block[lane_at(cell, LANE_U) + lane] += block[lane_at(cell, _L_PARAMS + _D) + lane]
    block[lane_at(cell, LANE_Y) + lane] += 1


@njit(cache=True, inline="always")
def _drive_lanes(block, drive, gdata, colptr, rows, x_field):
    # synaptic_drive for every lane, the same sums in the same order, into drive: per cell LANES summed
    # conductances (nS), then LANES sums of g x Vn_pre (nS mV). A separate array, so that its writes cannot alias
    # the block's reads (synapse p of lane l is gdata[p * LANES + l]).
    drive[:] = 0.0
    for j in range(colptr.shape[0] - 1):
        xj = _cell_at(j) + x_field
        vn = _cell_at(j) + _P + _PVN
        for p in range(colptr[j], colptr[j + 1]):
            gx = _U(2 * LANES) * _U(rows[p])
            gxv = gx + _NL
            gp = _U(p) * _NL
            for lane in range(_NL):
                g = gdata[gp + lane] * block[xj + lane]
                drive[gx + lane] += g
                drive[gxv + lane] += g * block[vn + lane]


@njit(cache=True)
def advance_lanes(block, drive, events, gdata, colptr, rows, dt):
    """``advance`` for LANES copies of one topology in lockstep (no external current); returns the spike count.

    ``block``, ``drive`` and ``events`` come from ``new_lanes`` (each lane filled by
    ``load_lane``), ``gdata`` (nnz * LANES,) holds the conductances in nS,
    synapse p of lane l at ``p * LANES + l``, in the block's precision. In
    double precision each lane gets exactly what ``advance`` computes for it
    alone (the same operations in the same order; tested bit for bit); in
    single precision the same operations rounded to float32. The spikes of
    the step are ``events[:count]``, each ``cell * LANES + lane`` (by cell,
    then lane), and the field LANE_FRAC of a spiking cell says at which
    fraction of the step it fired. The rare in-step spike is finished lane by lane
    after the vectorized full step.
    """
    real = block.dtype.type  # every constant in the block's precision: a float64 one would promote the loops
    n = colptr.shape[0] - 1
    dt = real(dt)  # the step in the block's precision from here on
    half = real(0.5) * dt
    two = real(2.0)
    _drive_lanes(block, drive, gdata, colptr, rows, _X)
    for i in range(n):
        o = _cell_at(i)
        p = o + _P
        d = _U(2 * LANES) * _U(i)
        for lane in range(_NL):
            vi = block[o + _V + lane]
            ui = block[o + _U_ + lane]
            xi = block[o + _X + lane]
            yi = block[o + _Y + lane]
            inv_tau = block[o + _INV_TAU + lane]
            vr = block[p + _PVR + lane]
            current = drive[d + _NL + lane] - vi * drive[d + lane]
            block[o + _VM + lane] = vi + half * (block[p + _PK + lane] * (vi - vr) * (vi - block[p + _PVT + lane])
                                                 - ui + current) * block[o + _INV_C + lane]  # fmt: skip
            block[o + _UM + lane] = ui + half * block[p + _PA + lane] * (block[p + _PB + lane] * (vi - vr) - ui)
            block[o + _XM + lane] = xi + half * yi * inv_tau
            block[o + _YM + lane] = yi - half * (two * yi + xi) * inv_tau
    _drive_lanes(block, drive, gdata, colptr, rows, _XM)  # from x at the half step
    n_spikes = 0
    for i in range(n):
        o = _cell_at(i)
        p = o + _P
        d = _U(2 * LANES) * _U(i)
        spikes = 0
        # Branch-free: the full step for every lane; the old state goes to the midpoint fields for the fix-up.
        for lane in range(_NL):
            vr = block[p + _PVR + lane]
            inv_tau = block[o + _INV_TAU + lane]
            vm = block[o + _VM + lane]
            um = block[o + _UM + lane]
            xm = block[o + _XM + lane]
            ym = block[o + _YM + lane]
            current = drive[d + _NL + lane] - vm * drive[d + lane]
            v0 = block[o + _V + lane]
            u0 = block[o + _U_ + lane]
            x0 = block[o + _X + lane]
            y0 = block[o + _Y + lane]
            v1 = v0 + dt * (block[p + _PK + lane] * (vm - vr) * (vm - block[p + _PVT + lane]) - um
                            + current) * block[o + _INV_C + lane]  # fmt: skip
            block[o + _V + lane] = v1
            block[o + _U_ + lane] = u0 + dt * block[p + _PA + lane] * (block[p + _PB + lane] * (vm - vr) - um)
            block[o + _X + lane] = x0 + dt * ym * inv_tau
            block[o + _Y + lane] = y0 - dt * (two * ym + xm) * inv_tau
            block[o + _VM + lane] = v0
            block[o + _UM + lane] = u0
            block[o + _XM + lane] = x0
            block[o + _YM + lane] = y0
            spikes += 1 if v1 >= block[p + _PVP + lane] else 0
        if spikes > 0:
            n_spikes = _finish_spikes(block, drive, o, p, d, dt, events, n_spikes, i)
    return n_spikes


@njit(cache=True, inline="always")
def _finish_spikes(block, drive, o, p, d, dt, events, count, cell):
    # As advance: the crossing, the spike rule, the rest of the step from the reset state (cell at o), for each
    # lane whose full step reached Vp; each goes to events. Returns the new event count.
    real = block.dtype.type
    one, two, zero = real(1.0), real(2.0), real(0.0)
    for lane in range(_NL):
        if block[o + _V + lane] < block[p + _PVP + lane]:
            continue
        events[count] = cell * LANES + lane
        count += 1
        v0 = block[o + _VM + lane]
        u0 = block[o + _UM + lane]
        x0 = block[o + _XM + lane]
        y0 = block[o + _YM + lane]
        v1 = block[o + _V + lane]
        u1 = block[o + _U_ + lane]
        x1 = block[o + _X + lane]
        y1 = block[o + _Y + lane]
        theta = (block[p + _PVP + lane] - v0) / (v1 - v0)
        if theta < zero:
            theta = zero
        k = block[p + _PK + lane]
        vr = block[p + _PVR + lane]
        vt = block[p + _PVT + lane]
        a = block[p + _PA + lane]
        b = block[p + _PB + lane]
        inv_cap = block[o + _INV_C + lane]
        inv_tau = block[o + _INV_TAU + lane]
        gx = drive[d + lane]
        gxv = drive[d + _NL + lane]
        vs = block[p + _PC + lane]
        us = u0 + theta * (u1 - u0) + block[p + _PD + lane]
        xs = x0 + theta * (x1 - x0)
        ys = y0 + theta * (y1 - y0) + one
        rest = (one - theta) * dt
        hr = real(0.5) * rest
        cur = gxv - vs * gx
        vq = vs + hr * (k * (vs - vr) * (vs - vt) - us + cur) * inv_cap
        uq = us + hr * a * (b * (vs - vr) - us)
        xq = xs + hr * ys * inv_tau
        yq = ys - hr * (two * ys + xs) * inv_tau
        cur = gxv - vq * gx
        block[o + _V + lane] = vs + rest * (k * (vq - vr) * (vq - vt) - uq + cur) * inv_cap
        block[o + _U_ + lane] = us + rest * a * (b * (vq - vr) - uq)
        block[o + _X + lane] = xs + rest * yq * inv_tau
        block[o + _Y + lane] = ys - rest * (two * yq + xq) * inv_tau
        block[o + _FRAC + lane] = theta
    return count


@njit(cache=True, inline="always")
def _external_current(step, bias, pulse_cell, pulse_start, pulse_stop, pulse_amp, out):
    for i in range(out.shape[0]):
        out[i] = bias[i]
    for p in range(pulse_cell.shape[0]):
        if pulse_start[p] <= step < pulse_stop[p]:
            out[pulse_cell[p]] += pulse_amp[p]


@njit(cache=True)
def run(v, u, x, y, params, colptr, rows, gdata, bias, pulse_cell, pulse_start, pulse_stop, pulse_amp,
        dt, n_steps, record_every, v_rec, x_rec, spike_step, spike_cell, spike_frac):  # fmt: skip
    """Integrate ``n_steps`` steps of ``dt`` ms in place and record.

    External current (pA) per step: ``bias`` (n,) plus every pulse p with
    ``pulse_start[p] <= step < pulse_stop[p]`` (steps) adding ``pulse_amp[p]``
    to cell ``pulse_cell[p]``. Every ``record_every`` steps the end-of-step
    ``v`` and ``x`` go to row ``step // record_every`` of ``v_rec`` and
    ``x_rec`` (n_rec, n); a cell that spiked during the recorded step shows
    its spike peak ``Vp`` there. Spikes go to the buffers ``spike_step``,
    ``spike_cell``, ``spike_frac`` (capacity,). Returns the number of spikes;
    a number above the capacity means the buffers overflowed.
    """
    n = v.shape[0]
    work = np.empty((N_WORK, n))
    prepare_work(params, work)
    i_ext = np.empty(n)
    spiked = np.zeros(n, dtype=np.bool_)
    frac = np.zeros(n)
    capacity = spike_step.shape[0]
    count = 0
    n_rec = v_rec.shape[0]
    for step in range(n_steps):
        _external_current(step, bias, pulse_cell, pulse_start, pulse_stop, pulse_amp, i_ext)
        if advance(v, u, x, y, params, colptr, rows, gdata, i_ext, dt, work, spiked, frac) > 0:
            for i in range(n):
                if spiked[i]:
                    if count < capacity:
                        spike_step[count] = step
                        spike_cell[count] = i
                        spike_frac[count] = frac[i]
                    count += 1
        if record_every > 0 and (step + 1) % record_every == 0:
            r = step // record_every
            if r < n_rec:
                for i in range(n):
                    v_rec[r, i] = params[i, _VP] if spiked[i] else v[i]
                    x_rec[r, i] = x[i]
    return count


@njit(parallel=True, cache=True)
def step_batch(V, U, X, Y, params, colptr, rows, gdata, i_ext, dt, work, spiked, spike_frac):
    """One step for ``m`` independent copies of one topology, in parallel.

    Shapes: V, U, X, Y, i_ext, spiked, spike_frac (m, n); params (m, n,
    N_PARAMS); gdata (m, nnz) sharing ``colptr``/``rows``; work (m, N_WORK, n).
    Each copy is computed exactly as ``advance`` computes it alone; each
    ``work[c]`` must have been filled by ``prepare_work`` for ``params[c]``.
    """
    for c in prange(V.shape[0]):
        advance(V[c], U[c], X[c], Y[c], params[c], colptr, rows, gdata[c], i_ext[c], dt, work[c],
                spiked[c], spike_frac[c])  # fmt: skip


@njit(parallel=True, cache=True)
def run_batch(V, U, X, Y, params, colptr, rows, gdata, bias, pulse_cell, pulse_start, pulse_stop, pulse_amp,
              dt, n_steps, record_every, v_rec, x_rec, spike_step, spike_cell, spike_frac, spike_count):  # fmt: skip
    """``run`` for ``m`` independent copies at once (one per prange iteration).

    As ``run``, with a leading copy axis on V, U, X, Y, params (m, n, P),
    gdata (m, nnz), bias (m, n), v_rec and x_rec (m, n_rec, n) and the spike
    buffers (m, capacity); the pulse protocol is shared. ``spike_count`` (m,)
    receives each copy's spike count.
    """
    for c in prange(V.shape[0]):
        spike_count[c] = run(V[c], U[c], X[c], Y[c], params[c], colptr, rows, gdata[c], bias[c], pulse_cell,
                             pulse_start, pulse_stop, pulse_amp, dt, n_steps, record_every, v_rec[c], x_rec[c],
                             spike_step[c], spike_cell[c], spike_frac[c])  # fmt: skip
