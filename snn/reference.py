"""An independent adaptive reference solver, used only to validate the kernels.

scipy's ``solve_ivp`` (DOP853, tight tolerances) integrates the equations of
docs/model.md §1 written afresh with dense algebra (a loop over the whole
matrix ``G``, none of the kernels' sparse layouts or shared step functions);
each spike is located exactly as an event ``v_i = Vp_i``, the reset is
applied there and integration restarts. Pulse edges are integration
boundaries, so piecewise constant currents are exact. Slow by design; the
right-hand side is compiled because DOP853 asks for it 12 times a step and
numpy's call overhead on a three-cell module was half the reference's time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from snn.cells import PARAM_NAMES, Param
from snn.network import Network
from snn.simulator import Pulse, check_duration, resting_state

#: Rows of the parameter table the right-hand side reads.
_K, _VR, _VT, _CAP, _A, _B, _TAU, _VN = range(8)
_COLUMNS = ("k", "Vr", "Vt", "C", "a", "b", "tau", "Vn")


@njit(cache=True)
def _rhs(s, i_ext, G, p):
    """d(v, u, x, y)/dt (mV/ms, pA/ms, 1/ms, 1/ms) of all cells; ``p`` (8, n) holds the rows ``_COLUMNS``."""
    n = G.shape[0]
    out = np.empty(4 * n)
    for i in range(n):
        g_x = 0.0
        g_x_vn = 0.0
        for j in range(n):
            g_x += G[i, j] * s[2 * n + j]
            g_x_vn += G[i, j] * s[2 * n + j] * p[_VN, j]
        v, u, x, y = s[i], s[n + i], s[2 * n + i], s[3 * n + i]
        i_syn = g_x_vn - v * g_x
        out[i] = (p[_K, i] * (v - p[_VR, i]) * (v - p[_VT, i]) - u + i_syn + i_ext[i]) / p[_CAP, i]
        out[n + i] = p[_A, i] * (p[_B, i] * (v - p[_VR, i]) - u)
        out[2 * n + i] = y / p[_TAU, i]
        out[3 * n + i] = -(2.0 * y + x) / p[_TAU, i]
    return out


@dataclass(frozen=True)
class ReferenceResult:
    """Spike times (ms) and cells, and the final state (4, n_cells)."""

    network: Network
    spike_t_ms: np.ndarray
    spike_cell: np.ndarray
    state: np.ndarray

    def spikes_of(self, label: str) -> np.ndarray:
        return self.spike_t_ms[self.spike_cell == self.network.index(label)]


def reference_simulate(
    network: Network,
    duration_ms: float,
    pulses: Sequence[Pulse] = (),
    bias_pA: np.ndarray | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    state: np.ndarray | None = None,
) -> ReferenceResult:
    """Simulate with event-located spikes; pulses are taken at their exact times (ms)."""
    duration_ms = check_duration(duration_ms)
    n = network.n_cells
    p = {name: network.params[:, Param.of(name)].copy() for name in PARAM_NAMES}
    G = np.ascontiguousarray(network.G, dtype=float)
    bias = np.zeros(n) if bias_pA is None else np.asarray(bias_pA, dtype=float)
    spiking = np.isfinite(p["Vp"])
    peak = np.where(spiking, p["Vp"], 0.0)
    cells = np.array([network.index(pulse.label) for pulse in pulses], dtype=int)
    starts = np.array([pulse.start_ms for pulse in pulses], dtype=float)
    stops = starts + np.array([pulse.duration_ms for pulse in pulses], dtype=float)
    amps = np.array([pulse.amplitude_pA for pulse in pulses], dtype=float)

    def current(t_mid: float) -> np.ndarray:
        i_ext = bias.copy()
        on = (starts <= t_mid) & (t_mid < stops)
        np.add.at(i_ext, cells[on], amps[on])
        return i_ext

    table = np.array([p[name] for name in _COLUMNS])

    def rhs(_t, s, i_ext):
        return _rhs(s, i_ext, G, table)

    def spike_event(_t, s, _i_ext):
        return np.max(s[:n][spiking] - peak[spiking]) if spiking.any() else -1.0

    spike_event.terminal = True
    spike_event.direction = 1.0

    s = (resting_state(network) if state is None else np.array(state, dtype=float)).reshape(-1)
    edges = np.unique(np.concatenate([[0.0, duration_ms], starts, stops]))
    edges = edges[(edges >= 0) & (edges <= duration_ms)]
    spike_t: list[float] = []
    spike_c: list[int] = []
    for t0, t1 in zip(edges[:-1], edges[1:], strict=True):
        i_ext = current(0.5 * (t0 + t1))
        t = t0
        while t < t1:
            sol = solve_ivp(rhs, (t, t1), s, method="DOP853", rtol=rtol, atol=atol, events=spike_event, args=(i_ext,))
            s = sol.y[:, -1].copy()
            t = float(sol.t[-1])
            if sol.status == 1 and sol.t_events[0].size:
                t = float(sol.t_events[0][0])
                s = sol.y_events[0][0].copy()
                v = s[:n]
                cell = int(np.argmax(np.where(spiking, v - peak, -np.inf)))
                spike_t.append(t)
                spike_c.append(cell)
                s[cell] = p["c"][cell]
                s[n + cell] += p["d"][cell]
                s[3 * n + cell] += 1.0
            elif sol.status != 0:
                raise RuntimeError(f"reference solver failed at t = {t} ms: {sol.message}")
    return ReferenceResult(network, np.array(spike_t), np.array(spike_c, dtype=np.int64), s.reshape(4, n))
