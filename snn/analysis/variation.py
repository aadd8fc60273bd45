"""Random parameter variations of a latch module (docs/model.md §8).

A variation of size ``spread``: draw xi from an 11-dimensional standard
normal (one component per neuron parameter, ``PARAM_NAMES``), rescale it to
unit norm and add ``spread * xi_p * base_p`` to each parameter p. Variants:
``one`` varies E1 only, ``same`` applies one variation to E1 and E2,
``independent`` gives each its own. I and the synapses stay nominal.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np

from snn.cells import N_PARAMS, RS, ModelError
from snn.viability import ModuleBatch


class Variant(StrEnum):
    one = "one"
    same = "same"
    independent = "independent"

    @property
    def varied(self) -> str:
        """Which neurons the variant varies, in words (for summaries)."""
        return {
            Variant.one: "E1 only (always E1; E2, I and the synapses nominal)",
            Variant.same: "E1 and E2 by the same variation (I and the synapses nominal)",
            Variant.independent: "E1 and E2, each by its own variation (I and the synapses nominal)",
        }[self]


def unit_directions(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` directions drawn uniformly on the unit sphere of parameter space, shape (n, N_PARAMS)."""
    xi = rng.standard_normal((n, N_PARAMS))
    return xi / np.linalg.norm(xi, axis=1, keepdims=True)


def check_spread(spread: float) -> float:
    if not (np.isfinite(spread) and 0.0 < spread <= 1.0):
        raise ModelError(f"spread = {spread}: use a fraction in (0, 1], e.g. 0.10 for a 10 % variation")
    return float(spread)


def varied_modules(
    variant: Variant | str,
    spread: float,
    xi_e1: np.ndarray,
    xi_e2: np.ndarray | None = None,
) -> ModuleBatch:
    """Modules with E1 (and, by variant, E2) varied along the unit directions ``xi_e1`` (and ``xi_e2``)."""
    variant = Variant(variant)
    spread = check_spread(spread)
    base = RS.as_row()
    batch = ModuleBatch.nominal(len(xi_e1))
    batch.params[:, 0] = base * (1.0 + spread * xi_e1)
    if variant is Variant.same:
        batch.params[:, 1] = batch.params[:, 0]
    elif variant is Variant.independent:
        if xi_e2 is None:
            raise ModelError("the independent variant needs a second set of directions for E2")
        batch.params[:, 1] = base * (1.0 + spread * xi_e2)
    return batch


def draw(variant: Variant | str, spread: float, n: int, seed: int, start: int = 0) -> tuple[np.ndarray, ModuleBatch]:
    """Samples ``start`` .. ``start + n`` of the experiment with ``seed``: directions (n, 2, N_PARAMS) and modules.

    Sample k depends only on (seed, k), so any chunk of an experiment can be drawn on its own and a chunked
    run equals an unchunked one.
    """
    xi = np.empty((n, 2, N_PARAMS))
    for j in range(n):
        rng = np.random.default_rng([seed, start + j])
        xi[j] = unit_directions(rng, 2)
    variant = Variant(variant)
    if variant is not Variant.independent:
        xi[:, 1] = xi[:, 0] if variant is Variant.same else 0.0
    return xi, varied_modules(variant, spread, xi[:, 0], xi[:, 1])
