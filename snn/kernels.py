"""The numerical core: numba kernels of the CPG network (docs/model.md §1).

Pure array-in/array-out functions. Every path (robot loop, offline
simulation, batch runs) calls ``advance``; ``run`` and ``run_batch`` loop
over it inside compiled code. The method is the explicit midpoint rule with
a fixed step ``dt`` (ms), its arithmetic and the spike rule written once in
``snn.midpoint`` (the viability classifier's many latch modules use the same
functions in ``snn.latch_lanes``, vectorized). A spike is detected when
``v`` reaches ``Vp`` at the end of a step; its time inside the step is found
by linear interpolation, the reset is applied there and the rest of the step
is integrated from the reset state. This keeps spike phases accurate to well
under a step.

Shapes: ``n`` cells, ``nnz`` synapses in the compressed-column form of ``G``
(``colptr``, ``rows``, ``gdata`` in nS: ``Network.csc``), ``params`` of shape
(n, N_PARAMS) with columns ``snn.cells.Param``; ``work`` (N_WORK, n) is
scratch with rows ``Work`` (``prepare_work`` fills 1/C and 1/tau).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from snn.cells import PARAM, plain_ints
from snn.jit import njit, prange
from snn.lanes import LANES, N_FIELDS, SET0, VP, U, load_state, put_cell, store_state
from snn.midpoint import spike_within_step, substep
from snn.network_lanes import run_block, synapse_table
from snn.run_protocol import external_current, log_spikes


class Work(IntEnum):
    """Rows of the scratch array ``work`` (N_WORK, n)."""

    GX = 0  # summed synaptic conductance into each cell (nS)
    GXV = 1  # sum of g x Vn_pre into each cell (nS mV)
    V_HALF = 2  # the state at the half step
    U_HALF = 3
    X_HALF = 4
    Y_HALF = 5
    INV_C = 6  # 1/C (1/pF), from prepare_work: divisions would dominate a step otherwise
    INV_TAU = 7  # 1/tau (1/ms), likewise


N_WORK = len(Work)
#: ``Work``'s rows as plain ints, for indexing inside the kernels (``snn.cells.plain_ints`` says why).
WORK = plain_ints(Work)


@njit(cache=True)
def prepare_work(params, work):
    """Fill the rows ``Work.INV_C`` (1/pF) and ``Work.INV_TAU`` (1/ms) of ``work`` for ``params``."""
    for i in range(params.shape[0]):
        work[WORK.INV_C, i] = 1.0 / params[i, PARAM.CAP]
        work[WORK.INV_TAU, i] = 1.0 / params[i, PARAM.TAU]


@njit(cache=True, inline="always")
def synaptic_drive(colptr, rows, gdata, params, x, work, row_x):
    """Into ``work[WORK.GX]`` the summed synaptic conductance (nS) and into ``work[WORK.GXV]`` sum g x Vn_pre.

    ``G`` comes by presynaptic column (CSC: ``colptr``, ``rows``, ``gdata``), so
    a silent cell (x exactly 0) costs one test however many synapses it makes.
    Each cell's inputs are summed in increasing presynaptic order. ``x`` is
    read from ``work[row_x]`` when ``row_x >= 0``, else from the ``x`` array.
    """
    n = colptr.shape[0] - 1
    for i in range(n):
        work[WORK.GX, i] = 0.0
        work[WORK.GXV, i] = 0.0
    for j in range(n):
        xj = work[row_x, j] if row_x >= 0 else x[j]
        if xj == 0.0:
            continue
        vn = params[j, PARAM.VN]
        for p in range(colptr[j], colptr[j + 1]):
            i = rows[p]
            g = gdata[p] * xj
            work[WORK.GX, i] += g
            work[WORK.GXV, i] += g * vn


@njit(cache=True, inline="always")
def _cell(params, work, i):
    # The cell tuple of snn.midpoint: (a, b, k, Vr, Vt, 1/C, 1/tau).
    return (
        params[i, PARAM.A],
        params[i, PARAM.B],
        params[i, PARAM.K],
        params[i, PARAM.VR],
        params[i, PARAM.VT],
        work[WORK.INV_C, i],
        work[WORK.INV_TAU, i],
    )


@njit(cache=True, inline="always")
def advance(v, u, x, y, params, colptr, rows, gdata, i_ext, dt, work, spiked, spike_frac):
    """Advance the state (v mV, u pA, x, y) by one step of ``dt`` ms in place.

    ``i_ext`` (pA, shape (n,)) is held constant over the step; ``work`` must
    have been filled by ``prepare_work`` for these ``params``. On return
    ``spiked[i]`` says whether cell i spiked during the step and
    ``spike_frac[i]`` at which fraction of the step. Returns the spike count.
    """
    n = v.shape[0]
    half = 0.5 * dt
    synaptic_drive(colptr, rows, gdata, params, x, work, -1)
    for i in range(n):
        # Exactly at rest with no input: the half step changes nothing. (Written out: as a helper returning the
        # condition, numba made the whole step three times slower.)
        if (
            x[i] == 0.0
            and y[i] == 0.0
            and u[i] == 0.0
            and v[i] == params[i, PARAM.VR]
            and i_ext[i] == 0.0
            and work[WORK.GX, i] == 0.0
        ):
            work[WORK.V_HALF, i] = v[i]
            work[WORK.U_HALF, i] = 0.0
            work[WORK.X_HALF, i] = 0.0
            work[WORK.Y_HALF, i] = 0.0
            continue
        state = (v[i], u[i], x[i], y[i])
        mid = substep(state, state, (work[WORK.GX, i], work[WORK.GXV, i] + i_ext[i]), _cell(params, work, i), half)
        work[WORK.V_HALF, i], work[WORK.U_HALF, i], work[WORK.X_HALF, i], work[WORK.Y_HALF, i] = mid
    synaptic_drive(colptr, rows, gdata, params, x, work, WORK.X_HALF)
    n_spikes = 0
    for i in range(n):
        spiked[i] = False
        spike_frac[i] = 0.0
        if (
            x[i] == 0.0
            and y[i] == 0.0
            and u[i] == 0.0
            and v[i] == params[i, PARAM.VR]
            and i_ext[i] == 0.0
            and work[WORK.GX, i] == 0.0
            and work[WORK.V_HALF, i] == v[i]
        ):
            continue  # at rest over the whole step
        cell = _cell(params, work, i)
        state = (v[i], u[i], x[i], y[i])
        mid = (work[WORK.V_HALF, i], work[WORK.U_HALF, i], work[WORK.X_HALF, i], work[WORK.Y_HALF, i])
        drive = (work[WORK.GX, i], work[WORK.GXV, i] + i_ext[i])
        new = substep(state, mid, drive, cell, dt)
        if new[0] >= params[i, PARAM.VP]:
            new, theta = spike_within_step(
                state, new, drive, cell, (params[i, PARAM.C], params[i, PARAM.D], params[i, PARAM.VP]), dt
            )
            spiked[i] = True
            spike_frac[i] = theta
            n_spikes += 1
        v[i], u[i], x[i], y[i] = new
    return n_spikes


@njit(cache=True, inline="always")
def _record(step, record_every, params, spiked, v, x, v_rec, x_rec):
    r = step // record_every
    if r < v_rec.shape[0]:
        for i in range(v.shape[0]):
            v_rec[r, i] = params[i, PARAM.VP] if spiked[i] else v[i]
            x_rec[r, i] = x[i]


@njit(cache=True)
def run(
    v,
    u,
    x,
    y,
    params,
    colptr,
    rows,
    gdata,
    bias,
    pulse_cell,
    pulse_start,
    pulse_stop,
    pulse_amp,
    dt,
    n_steps,
    record_every,
    v_rec,
    x_rec,
    spike_step,
    spike_cell,
    spike_frac,
):
    """Integrate ``n_steps`` steps of ``dt`` ms in place and record.

    External current (pA) per step: ``bias`` (n,) plus every pulse p with
    ``pulse_start[p] <= step < pulse_stop[p]`` (steps) adding ``pulse_amp[p]``
    to cell ``pulse_cell[p]``. Every ``record_every`` steps the end-of-step
    ``v`` and ``x`` go to row ``step // record_every`` of ``v_rec`` and
    ``x_rec`` (n_rec, n); a cell that spiked during the recorded step shows
    its spike peak ``Vp`` there. Spikes go to the buffers ``spike_step``,
    ``spike_cell``, ``spike_frac`` (capacity,). Returns the number of spikes;
    a number above the capacity means the buffers overflowed.

    A network of up to LANES cells is stepped in a lane group
    (``snn.network_lanes.run_block``: two to three times as fast on the CPG
    rings, the same numbers bit for bit); a larger one steps with ``advance``.
    """
    n = v.shape[0]
    if n > LANES:
        i_ext = np.zeros(n)
        spiked = np.zeros(n, dtype=np.bool_)
        frac = np.zeros(n)
        count = 0
        work = np.empty((N_WORK, n))
        prepare_work(params, work)
        for step in range(n_steps):
            external_current(step, bias, pulse_cell, pulse_start, pulse_stop, pulse_amp, i_ext)
            if advance(v, u, x, y, params, colptr, rows, gdata, i_ext, dt, work, spiked, frac) > 0:
                count = log_spikes(step, spiked, frac, count, spike_step, spike_cell, spike_frac)
            if record_every > 0 and (step + 1) % record_every == 0:
                _record(step, record_every, params, spiked, v, x, v_rec, x_rec)
        return count
    block = np.zeros(N_FIELDS * LANES)
    block[VP * LANES : (VP + 1) * LANES] = np.inf
    for i in range(n):
        put_cell(block, i, params[i], 0)
        store_state(block, SET0, U(i), (v[i], u[i], x[i], y[i]))
    table = synapse_table(colptr, rows, gdata, x, y)
    count, s = run_block(
        block,
        table,
        n,
        dt,
        n_steps,
        bias,
        pulse_cell,
        pulse_start,
        pulse_stop,
        pulse_amp,
        record_every,
        v_rec,
        x_rec,
        spike_step,
        spike_cell,
        spike_frac,
    )
    for i in range(n):
        v[i], u[i], x[i], y[i] = load_state(block, s, U(i))
    return count


@njit(parallel=True, cache=True)
def run_batch(
    V,
    U,
    X,
    Y,
    params,
    colptr,
    rows,
    gdata,
    bias,
    pulse_cell,
    pulse_start,
    pulse_stop,
    pulse_amp,
    dt,
    n_steps,
    record_every,
    v_rec,
    x_rec,
    spike_step,
    spike_cell,
    spike_frac,
    spike_count,
):
    """``run`` for ``m`` independent copies at once (one per prange iteration).

    As ``run``, with a leading copy axis on V, U, X, Y, params (m, n, P),
    gdata (m, nnz), bias (m, n), v_rec and x_rec (m, n_rec, n) and the spike
    buffers (m, capacity); the pulse protocol is shared. ``spike_count`` (m,)
    receives each copy's spike count.
    """
    for c in prange(V.shape[0]):
        spike_count[c] = run(
            V[c],
            U[c],
            X[c],
            Y[c],
            params[c],
            colptr,
            rows,
            gdata[c],
            bias[c],
            pulse_cell,
            pulse_start,
            pulse_stop,
            pulse_amp,
            dt,
            n_steps,
            record_every,
            v_rec[c],
            x_rec[c],
            spike_step[c],
            spike_cell[c],
            spike_frac[c],
        )
