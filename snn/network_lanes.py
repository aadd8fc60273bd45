"""A network of up to LANES cells held in one lane group (``snn.lanes``): the layout ``kernels.run`` steps.

Its cells sit side by side, so the cell loops of a step vectorize (padded
to whole vectors: padding lanes are zero with Vp = inf, so they stay zero
and never spike), and the synaptic drive is summed per postsynaptic cell,
in registers, over the synapses of the cells that have spiked at least once
(x and y are exactly 0 until a cell's first spike, and ``kernels.advance``
skips such cells too). The arithmetic is ``snn.midpoint``'s in ``advance``'s
order, so the numbers are ``advance``'s, bit for bit (tested).
"""

from __future__ import annotations

import numpy as np

from snn.jit import njit
from snn.lanes import LANES, NL, OVN, OVP, OX, SET0, SET1, U, cell_of, load_state, spike_of, store_state
from snn.midpoint import spike_within_step, substep
from snn.run_protocol import external_current, log_spikes


@njit(cache=True)
def synapse_table(colptr, rows, gdata, x, y):
    """The synapses grouped by postsynaptic cell, each group in increasing presynaptic order (advance's order).

    Returns (rowptr, cols, g, live, live_ptr, live_cols, live_g): the whole
    table, a flag per cell for "live" (x or y not 0 now; ``run_block`` adds
    a cell at its first spike) and the same table restricted to the
    synapses of live cells.
    """
    n = colptr.shape[0] - 1
    rowptr = np.zeros(n + 1, dtype=np.int64)
    for p in range(rows.shape[0]):
        rowptr[rows[p] + 1] += 1
    for i in range(n):
        rowptr[i + 1] += rowptr[i]
    cols = np.empty(rows.shape[0], dtype=np.int64)
    g = np.empty(rows.shape[0])
    fill = rowptr[:-1].copy()
    for j in range(n):
        for p in range(colptr[j], colptr[j + 1]):
            cols[fill[rows[p]]] = j
            g[fill[rows[p]]] = gdata[p]
            fill[rows[p]] += 1
    live = np.zeros(n)
    for i in range(n):
        if x[i] != 0.0 or y[i] != 0.0:
            live[i] = 1.0
    live_ptr = np.zeros(n + 1, dtype=np.int64)
    live_cols = np.empty(cols.shape[0], dtype=np.uint64)
    live_g = np.empty_like(g)
    restrict(rowptr, cols, g, live, live_ptr, live_cols, live_g)
    return rowptr, cols, g, live, live_ptr, live_cols, live_g


@njit(cache=True)
def restrict(rowptr, cols, g, live, live_ptr, live_cols, live_g):
    """Fill the live part of the table: the synapses whose presynaptic cell is live, in the same order."""
    k = 0
    for i in range(rowptr.shape[0] - 1):
        live_ptr[i] = k
        for q in range(rowptr[i], rowptr[i + 1]):
            if live[cols[q]] != 0.0:
                live_cols[k] = cols[q]
                live_g[k] = g[q]
                k += 1
    live_ptr[rowptr.shape[0] - 1] = k


@njit(cache=True, inline="always")
def live_drive(block, drive, live_ptr, live_cols, live_g, n, x_set):
    """advance's synaptic_drive with x from the state set at ``x_set``: ``drive[i]`` (nS), ``drive[LANES + i]`` (nS mV).

    Summed per postsynaptic cell in registers, over the live synapses only:
    advance skips a presynaptic cell whose x is exactly 0, and x and y stay
    exactly 0 until a cell's first spike, when it joins the live cells.
    """
    for i in range(n):
        gx = 0.0
        gxv = 0.0
        for q in range(live_ptr[i], live_ptr[i + 1]):
            j = live_cols[q]
            gq = live_g[q] * block[x_set + OX + j]
            gx += gq
            gxv += gq * block[OVN + j]
        drive[i] = gx
        drive[NL + i] = gxv


@njit(cache=True)
def run_block(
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
):
    """``kernels.run`` for a network of ``n`` <= LANES cells held in ``block`` (its state in set 0).

    ``table`` is the ``synapse_table`` (updated as cells first spike); the
    other arguments are ``run``'s. Returns (spike count, offset of the state
    set that holds the final state).
    """
    # The whole run is one function with the step in its loop: numba counts references to the arrays a function
    # is handed, and a step called (or inlined with its branches) once per step paid for about 16 atomic
    # reference updates each time, a third of the step. Only straight-line helpers are inlined here.
    n = U(n)
    # The cell loops run to a multiple of 8 (whole vectors, no scalar remainder); the padding lanes are zero and
    # have Vp = inf, so they stay zero and never spike.
    lanes = min(NL, (n + U(7)) // U(8) * U(8))
    half = 0.5 * dt
    drive = np.zeros(2 * LANES)
    i_ext = np.zeros(LANES)  # as wide as the group: the padding lanes read it too
    spiked = np.zeros(n, dtype=np.bool_)
    frac = np.zeros(n)
    count = 0
    rowptr, cols, g, live, live_ptr, live_cols, live_g = table
    cur, nxt = SET0, SET1
    for step in range(n_steps):
        external_current(step, bias, pulse_cell, pulse_start, pulse_stop, pulse_amp, i_ext)
        live_drive(block, drive, live_ptr, live_cols, live_g, n, cur)
        for i in range(lanes):
            s = load_state(block, cur, i)
            mid = substep(s, s, (drive[i], drive[NL + i] + i_ext[i]), cell_of(block, U(0), i), half)
            store_state(block, nxt, i, mid)
        live_drive(block, drive, live_ptr, live_cols, live_g, n, nxt)  # from x at the half step
        crossings = 0
        for i in range(lanes):
            new = substep(
                load_state(block, cur, i),
                load_state(block, nxt, i),
                (drive[i], drive[NL + i] + i_ext[i]),
                cell_of(block, U(0), i),
                dt,
            )
            store_state(block, nxt, i, new)
            crossings += 1 if new[0] >= block[OVP + i] else 0
        if crossings > 0:
            joined = False
            for i in range(n):
                spiked[i] = block[nxt + i] >= block[OVP + i]
                if spiked[i]:
                    new, theta = spike_within_step(
                        load_state(block, cur, i),
                        load_state(block, nxt, i),
                        (drive[i], drive[NL + i] + i_ext[i]),
                        cell_of(block, U(0), i),
                        spike_of(block, U(0), i),
                        dt,
                    )
                    store_state(block, nxt, i, new)
                    frac[i] = theta
                    if live[i] == 0.0:  # its first spike: its synapses count from the next step on
                        live[i] = 1.0
                        joined = True
            if joined:
                restrict(rowptr, cols, g, live, live_ptr, live_cols, live_g)
            count = log_spikes(step, spiked, frac, count, spike_step, spike_cell, spike_frac)
        if record_every > 0 and (step + 1) % record_every == 0:
            r = step // record_every
            if r < v_rec.shape[0]:
                for i in range(n):  # a cell that spiked in the step shows its spike peak
                    v_rec[r, i] = block[OVP + i] if crossings > 0 and spiked[i] else block[nxt + i]
                    x_rec[r, i] = block[nxt + OX + i]
        cur, nxt = nxt, cur
    return count, cur
