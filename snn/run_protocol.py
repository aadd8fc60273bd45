"""What a run does around each step of the network: the pulse protocol's current and the spike log.

Shared by the two layouts of ``kernels.run`` (``advance`` for any network,
``network_lanes.run_block`` for one of up to LANES cells).
"""

from __future__ import annotations

from snn.jit import njit


@njit(cache=True, inline="always")
def external_current(step, bias, pulse_cell, pulse_start, pulse_stop, pulse_amp, out):
    """Into ``out`` the external current (pA) at ``step``: ``bias`` plus the pulses on at that step."""
    for i in range(bias.shape[0]):
        out[i] = bias[i]
    for p in range(pulse_cell.shape[0]):
        if pulse_start[p] <= step < pulse_stop[p]:
            out[pulse_cell[p]] += pulse_amp[p]


@njit(cache=True, inline="always")
def log_spikes(step, spiked, frac, count, spike_step, spike_cell, spike_frac):
    """Append the step's spikes to the buffers (while they have room); returns the new count."""
    for i in range(spiked.shape[0]):
        if spiked[i]:
            if count < spike_step.shape[0]:
                spike_step[count] = step
                spike_cell[count] = i
                spike_frac[count] = frac[i]
            count += 1
    return count
