"""Cell types of the CPG as frozen data (docs/model.md §1).

Each cell is an Izhikevich neuron with an alpha-function synapse. A cell type
is an immutable record of the eleven parameters below; the kernels receive
them as one row of a ``(n_cells, N_PARAMS)`` array in the order of
``PARAM_NAMES``.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import asdict, dataclass, replace
from enum import IntEnum

import numpy as np

#: Parameter order of a row of the kernels' parameter array.
PARAM_NAMES: tuple[str, ...] = ("a", "b", "c", "d", "C", "k", "Vr", "Vt", "Vp", "Vn", "tau")

#: Unit of every parameter, for tables and error messages.
PARAM_UNITS: dict[str, str] = {
    "a": "1/ms",
    "b": "nS",
    "c": "mV",
    "d": "pA",
    "C": "pF",
    "k": "nS/mV",
    "Vr": "mV",
    "Vt": "mV",
    "Vp": "mV",
    "Vn": "mV",
    "tau": "ms",
}

N_PARAMS = len(PARAM_NAMES)


class Param(IntEnum):
    """Column of each parameter in a row of the kernels' parameter array (``PARAM_NAMES`` order)."""

    A = 0
    B = 1
    C = 2
    D = 3
    CAP = 4  # the membrane capacitance C
    K = 5
    VR = 6
    VT = 7
    VP = 8
    VN = 9
    TAU = 10

    @staticmethod
    def of(name: str) -> Param:
        """The column of the parameter called ``name`` in ``PARAM_NAMES`` ("a", "C", "Vr", ...)."""
        return Param(PARAM_NAMES.index(name))


def plain_ints(members: type[IntEnum]) -> tuple:
    """An IntEnum's members as a named tuple of plain ints (``plain_ints(Param).CAP == 4``), for the kernels.

    numba 0.61, the newest that Debian 13's llvmlite 0.44 pairs with (the armhf route of docs/hardware.md),
    cannot index an array with an IntEnum member; every numba can with a plain int.
    """
    return namedtuple(f"{members.__name__}Ints", list(members.__members__))(*(int(m) for m in members))


#: ``Param``'s columns as plain ints, for indexing inside the kernels.
PARAM = plain_ints(Param)


class ModelError(ValueError):
    """A cell type, network or stimulus that the model cannot simulate."""


@dataclass(frozen=True)
class CellType:
    """Parameters of one Izhikevich cell with an alpha synapse.

    Attributes are in the units of ``PARAM_UNITS``: a (1/ms), b (nS), c (mV),
    d (pA), C (pF), k (nS/mV), Vr, Vt, Vp, Vn (mV), tau (ms). ``Vp = inf``
    makes a non-spiking (graded) cell such as a muscle cell.
    """

    name: str
    a: float
    b: float
    c: float
    d: float
    C: float
    k: float
    Vr: float
    Vt: float
    Vp: float
    Vn: float
    tau: float

    def __post_init__(self) -> None:
        for check in (_check_finite, _check_positive, _check_peak_above_reset):
            check(self)

    @property
    def spiking(self) -> bool:
        """True for cells that fire action potentials (finite spike peak)."""
        return math.isfinite(self.Vp)

    @property
    def excitatory(self) -> bool:
        """True when the synaptic reversal potential depolarizes a resting cell."""
        return self.Vn > self.Vr

    @staticmethod
    def from_row(name: str, row) -> CellType:
        """A cell type from one row of parameters in ``PARAM_NAMES`` order (checked as any other)."""
        return CellType(name, **{k: float(v) for k, v in zip(PARAM_NAMES, row, strict=True)})

    def as_row(self) -> np.ndarray:
        """The parameters as one row in ``PARAM_NAMES`` order, shape (N_PARAMS,)."""
        return np.array([getattr(self, name) for name in PARAM_NAMES], dtype=np.float64)

    def with_params(self, **changes: float) -> CellType:
        """A new cell type with some parameters changed (this one is unchanged)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, float | str]:
        return asdict(self)


def _check_finite(cell: CellType) -> None:
    for name in PARAM_NAMES:
        value = getattr(cell, name)
        if not isinstance(value, (int, float)) or math.isnan(value):
            raise ModelError(f"cell type {cell.name!r}: parameter {name} is {value!r}; it must be a number")
        if math.isinf(value) and name != "Vp":
            raise ModelError(
                f"cell type {cell.name!r}: parameter {name} is {value}; only Vp may be infinite (a non-spiking cell)"
            )


def _check_positive(cell: CellType) -> None:
    for name in ("C", "tau"):
        if getattr(cell, name) <= 0:
            raise ModelError(
                f"cell type {cell.name!r}: {name} = {getattr(cell, name)} {PARAM_UNITS[name]}; it must be > 0"
            )
    if cell.a < 0 or cell.k < 0:
        raise ModelError(f"cell type {cell.name!r}: a = {cell.a} and k = {cell.k} must both be >= 0")


def _check_peak_above_reset(cell: CellType) -> None:
    if cell.spiking and cell.Vp <= cell.c:
        raise ModelError(
            f"cell type {cell.name!r}: spike peak Vp = {cell.Vp} mV must lie above the reset c = {cell.c} mV"
        )


#: Regular-spiking excitatory cell (Izhikevich 2007; docs/model.md §1).
RS = CellType("RS", a=0.03, b=-2.0, c=-50.0, d=100.0, C=100.0, k=0.7, Vr=-60.0, Vt=-40.0, Vp=35.0, Vn=0.0, tau=5.0)

#: Low-threshold-spiking inhibitory cell (Izhikevich 2007; docs/model.md §1).
LTS = CellType("LTS", a=0.03, b=8.0, c=-53.0, d=20.0, C=100.0, k=1.0, Vr=-56.0, Vt=-42.0, Vp=20.0, Vn=-70.0, tau=20.0)

#: Non-spiking muscle cell (docs/model.md §4). With k = 0 the Izhikevich
#: equations become linear: u relaxes within 1/a = 1 ms onto a leak b (v - Vr),
#: so the membrane is a two-pole low-pass filter of its synaptic input with
#: time constants of about 1.4 ms and 3.6 ms. Its force is its depolarization
#: v - Vr. Vt, c and Vn are unused (it never spikes and drives no synapse).
MUSCLE = CellType(
    "muscle", a=1.0, b=20.0, c=-60.0, d=0.0, C=100.0, k=0.0, Vr=-60.0, Vt=-40.0, Vp=math.inf, Vn=0.0, tau=5.0
)

CELL_TYPES: dict[str, CellType] = {cell.name: cell for cell in (RS, LTS, MUSCLE)}
