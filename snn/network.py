"""A network is data: cell types, labels and a conductance matrix.

``G[i, j]`` (nS) is the peak conductance that a spike of cell ``j`` opens in
cell ``i``; the synapse's reversal potential is the presynaptic cell's ``Vn``.
Circuits (``snn.circuits``) are functions that build networks; nothing else
knows the wiring.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from snn.cells import N_PARAMS, PARAM_NAMES, CellType, ModelError


@dataclass(frozen=True, eq=False)
class Network:
    """Cells, their labels and the conductance matrix ``G`` (nS), shape (n, n).

    Labels follow ``<module>.<cell>`` for latch cells (``A.E1``, ``rB.I``) and
    plain names for the rest (``ext1``, ``flex3``, ``aversive``). The object is
    immutable: ``G`` and the derived arrays are read-only.
    """

    labels: tuple[str, ...]
    cells: tuple[CellType, ...]
    G: np.ndarray
    name: str = "network"
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "labels", tuple(self.labels))
        object.__setattr__(self, "cells", tuple(self.cells))
        G = np.array(self.G, dtype=np.float64)  # a private copy
        n = len(self.labels)
        if len(self.cells) != n:
            raise ModelError(f"{self.name}: {n} labels but {len(self.cells)} cell types; give one type per label")
        if G.shape != (n, n):
            raise ModelError(f"{self.name}: G has shape {G.shape}; a network of {n} cells needs shape ({n}, {n})")
        if not np.all(np.isfinite(G)):
            bad = tuple(int(i) for i in np.argwhere(~np.isfinite(G))[0])
            raise ModelError(f"{self.name}: G{list(bad)} is {G[bad]}; conductances must be finite")
        if np.any(G < 0):
            i, j = (int(k) for k in np.argwhere(G < 0)[0])
            raise ModelError(
                f"{self.name}: G[{i}, {j}] ({self.labels[j]} -> {self.labels[i]}) is {G[i, j]} nS; "
                "conductances must be >= 0 (the sign of a synapse comes from the presynaptic Vn)"
            )
        duplicates = sorted({label for label in self.labels if self.labels.count(label) > 1})
        if duplicates:
            raise ModelError(f"{self.name}: duplicate labels {duplicates}; every cell needs its own label")
        G.setflags(write=False)
        object.__setattr__(self, "G", G)
        object.__setattr__(self, "_index", {label: i for i, label in enumerate(self.labels)})

    @property
    def n_cells(self) -> int:
        return len(self.labels)

    def index(self, label: str) -> int:
        """Position of the cell called ``label``."""
        try:
            return self._index[label]
        except KeyError:
            raise ModelError(f"{self.name}: no cell labelled {label!r}; cells are {list(self.labels)}") from None

    def indices(self, labels: Iterable[str]) -> np.ndarray:
        """Positions of several cells, shape (len(labels),)."""
        return np.array([self.index(label) for label in labels], dtype=np.int64)

    @cached_property
    def params(self) -> np.ndarray:
        """Cell parameters, shape (n_cells, N_PARAMS), columns in ``PARAM_NAMES`` order."""
        rows = np.stack([cell.as_row() for cell in self.cells]) if self.cells else np.zeros((0, N_PARAMS))
        rows.setflags(write=False)
        return rows

    @cached_property
    def modules(self) -> tuple[str, ...]:
        """Latch modules, in the order their cells appear (``("A", "B", ...)``)."""
        seen: dict[str, None] = {}
        for label in self.labels:
            if "." in label:
                seen.setdefault(label.split(".", 1)[0], None)
        return tuple(seen)

    @cached_property
    def csc(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``G`` by presynaptic column: (colptr (n+1,), rows (nnz,) postsynaptic cells, data (nnz,) nS).

        The synapses of presynaptic cell j are ``colptr[j]:colptr[j+1]``, by
        increasing postsynaptic cell; this is the order of the kernels' ``gdata``.
        """
        cols, rows = np.nonzero(self.G.T)
        colptr = np.zeros(self.n_cells + 1, dtype=np.int64)
        np.add.at(colptr, cols + 1, 1)
        colptr = np.cumsum(colptr)
        parts = (colptr, rows.astype(np.int64), self.G[rows, cols].copy())
        for part in parts:
            part.setflags(write=False)
        return parts

    def synapses(self) -> list[tuple[str, str, float]]:
        """Every synapse as (pre label, post label, conductance nS)."""
        rows, cols = np.nonzero(self.G)
        return [(self.labels[j], self.labels[i], float(self.G[i, j])) for i, j in zip(rows, cols, strict=True)]

    def with_G(self, G: np.ndarray) -> Network:
        """The same cells with another conductance matrix."""
        return Network(self.labels, self.cells, G, self.name)

    def with_cells(self, cells: Sequence[CellType]) -> Network:
        """The same wiring with other cell types (one per cell)."""
        return Network(self.labels, tuple(cells), self.G, self.name)

    def describe(self) -> dict:
        """A JSON-ready description: labels, types, modules and the sparse G."""
        return {
            "name": self.name,
            "labels": list(self.labels),
            "types": [cell.name for cell in self.cells],
            "modules": list(self.modules),
            "param_names": list(PARAM_NAMES),
            "synapses": [{"pre": pre, "post": post, "g_nS": g} for pre, post, g in self.synapses()],
        }


class NetworkBuilder:
    """Collects cells and synapses, then freezes them into a ``Network``."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._labels: list[str] = []
        self._cells: list[CellType] = []
        self._synapses: list[tuple[str, str, float]] = []

    def add(self, label: str, cell: CellType) -> str:
        """Add one cell and return its label."""
        if label in self._labels:
            raise ModelError(f"{self.name}: a cell labelled {label!r} exists already")
        self._labels.append(label)
        self._cells.append(cell)
        return label

    def connect(self, pre: str, post: str, g_nS: float) -> None:
        """Add a synapse of peak conductance ``g_nS`` from ``pre`` to ``post`` (summed if repeated)."""
        self._synapses.append((pre, post, float(g_nS)))

    def build(self) -> Network:
        index = {label: i for i, label in enumerate(self._labels)}
        G = np.zeros((len(self._labels), len(self._labels)))
        for pre, post, g in self._synapses:
            for label in (pre, post):
                if label not in index:
                    raise ModelError(f"{self.name}: synapse {pre} -> {post} names unknown cell {label!r}")
            G[index[post], index[pre]] += g
        return Network(tuple(self._labels), tuple(self._cells), G, self.name)
