"""The closed-loop controller law, hardware-agnostic (docs/model.md §4 and §5).

Feedback currents in (from actuator extensions z in [0, 1]), muscle efforts
out (in [-1, 1]). Only the labels of the network are used: modules ``A``..``D``
(and ``rA``..``rD`` of the reverse ring) and muscle cells ``ext1``..``flex4``.
"""

from __future__ import annotations

import numpy as np

from snn.cells import ModelError, Param
from snn.circuits import EXTENDS, FLEXES, REVERSE_PREFIX, RING_MODULES
from snn.jit import njit
from snn.network import Network

#: Proprioceptive gain of the original robot (pA), docs/model.md §5.
K_P_PA = 25.0
#: Muscle depolarization difference (mV) that commands full effort.
EFFORT_FULL_SCALE_MV = 4.0
N_ACTUATORS = 4


@njit(cache=True)
def feedback_kernel(z, k_p, targets, ext, flex, out):
    """out[targets[m]] = -k_p (|1 - z[ext[m]]| + |z[flex[m]]|) (pA); other cells 0."""
    out[:] = 0.0
    for m in range(targets.shape[0]):
        out[targets[m]] = -k_p * (abs(1.0 - z[ext[m]]) + abs(z[flex[m]]))


@njit(cache=True)
def efforts_kernel(v, extensors, flexors, vr_ext, vr_flex, full_scale_mV, out):
    """out[a] = clip(((v_ext - Vr) - (v_flex - Vr)) / full_scale, -1, 1) for each actuator a."""
    for a in range(out.shape[0]):
        drive = ((v[extensors[a]] - vr_ext[a]) - (v[flexors[a]] - vr_flex[a])) / full_scale_mV
        out[a] = min(1.0, max(-1.0, drive))


class ControllerLaw:
    """Feedback currents and muscle efforts for one network.

    Module m receives ``-k_p (|1 - z_ext| + |z_flex|)`` (pA) into its E1, where
    ext and flex are the actuators that m's predecessor extends and contracts:
    the state is held until the predecessor's movement is complete. In the
    reverse ring (rD -> rC -> rB -> rA) the predecessor of rm is r(m+1).
    """

    def __init__(
        self, network: Network, k_p_pA: float = K_P_PA, effort_full_scale_mV: float = EFFORT_FULL_SCALE_MV
    ) -> None:
        if not np.isfinite(k_p_pA) or k_p_pA < 0:
            raise ModelError(f"k_p = {k_p_pA} pA; the feedback gain must be finite and >= 0")
        if not np.isfinite(effort_full_scale_mV) or effort_full_scale_mV <= 0:
            raise ModelError(f"effort full scale = {effort_full_scale_mV} mV; it must be > 0")
        self.network = network
        self.k_p_pA = float(k_p_pA)
        self.effort_full_scale_mV = float(effort_full_scale_mV)
        targets, ext, flex = [], [], []
        rings = [(RING_MODULES, 1)]
        if REVERSE_PREFIX + RING_MODULES[0] in network.modules:
            rings.append((RING_MODULES, -1))
        for modules, direction in rings:
            prefix = "" if direction == 1 else REVERSE_PREFIX
            for m, module in enumerate(modules):
                predecessor = modules[(m - direction) % len(modules)]
                targets.append(network.index(f"{prefix}{module}.E1"))
                ext.append(EXTENDS[predecessor] - 1)
                flex.append(FLEXES[predecessor] - 1)
        self._targets = np.array(targets, dtype=np.int64)
        self._ext = np.array(ext, dtype=np.int64)
        self._flex = np.array(flex, dtype=np.int64)
        self._extensors = network.indices([f"ext{a}" for a in range(1, N_ACTUATORS + 1)])
        self._flexors = network.indices([f"flex{a}" for a in range(1, N_ACTUATORS + 1)])
        self._vr_ext = network.params[self._extensors, Param.VR]
        self._vr_flex = network.params[self._flexors, Param.VR]
        self._currents = np.zeros(network.n_cells)

    def feedback_currents(self, z: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Proprioceptive currents (pA, shape (n_cells,)) for extensions ``z`` (4,) in [0, 1]."""
        z = np.asarray(z, dtype=np.float64)
        if z.shape != (N_ACTUATORS,):
            raise ModelError(f"z has shape {z.shape}; give the extension of the {N_ACTUATORS} actuators")
        out = self._currents if out is None else out
        feedback_kernel(z, self.k_p_pA, self._targets, self._ext, self._flex, out)
        return out

    def muscle_efforts(self, v: np.ndarray) -> np.ndarray:
        """Effort commands in [-1, 1], shape (4,), from membrane voltages ``v`` (mV, shape (n_cells,)).

        Effort i grows with the depolarization of extensor i minus that of
        flexor i; the sign is the motor direction (positive extends).
        """
        out = np.empty(N_ACTUATORS)
        efforts_kernel(v, self._extensors, self._flexors, self._vr_ext, self._vr_flex, self.effort_full_scale_mV, out)
        return out

    def kernel_args(self) -> tuple:
        """The law's arrays in the order ``snn.cpg.closed_loop_step`` takes them."""
        return (self._targets, self._ext, self._flex, self._extensors, self._flexors, self._vr_ext, self._vr_flex)
