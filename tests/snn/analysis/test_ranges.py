"""``cpgbot ranges``: one-at-a-time viable ranges of the latch module, each bound with its reason."""

from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pandas as pd
import pytest

from snn.analysis.ranges import DOMAIN_EDGE, NOT_REACHED, PARAMETERS, modules_with, search_bound
from snn.viability import OUTCOMES, classify, classify_reference
from tests.command import cpgbot


def _reference(module):
    params, g_exc, g_inh, g_rst = module
    return OUTCOMES[classify_reference(params, g_exc, g_inh, g_rst)[0]]


def _both(parameter, values):
    batch = modules_with(parameter, np.asarray(values, dtype=float))
    kernel = [OUTCOMES[k] for k in classify(batch)[0]]
    modules = [(batch.params[k], batch.G_exc[k], batch.G_inh[k], batch.G_rst[k]) for k in range(len(batch))]
    return kernel, modules


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    out = tmp_path_factory.mktemp("ranges") / "ranges.csv"
    done = cpgbot("ranges", "--out", out)
    assert done.returncode == 0, done.stderr
    assert "tau" in done.stdout and "not_resettable" in done.stdout
    return pd.read_csv(out).set_index("parameter")


@pytest.mark.slow
def test_ranges_table_has_every_parameter_with_a_reason_per_bound(table):
    assert list(table.columns) == ["min", "nominal", "max", "unit", "min_reason", "max_reason"]
    assert len(table) == 14 and "G_inh" in table.index
    reasons = set(OUTCOMES[1:]) | {DOMAIN_EDGE, NOT_REACHED}
    assert set(table["min_reason"]) | set(table["max_reason"]) <= reasons
    assert table.loc["k", "min"] == 0.0 and table.loc["k", "min_reason"] == DOMAIN_EDGE  # still works with k = 0
    assert table.loc["G_inh", "max"] == np.inf and table.loc["G_inh", "max_reason"] == NOT_REACHED
    assert table.loc["G_rst", "max_reason"] == "self_reset"  # a larger G_rst makes I fire from the cycle itself
    assert (table["min"] < table["nominal"]).all() and (table["nominal"] < table["max"]).all()


@pytest.mark.slow
def test_at_every_bound_both_classifiers_find_it_viable_and_just_past_it_failing_as_its_reason_says():
    kernel_cases, reference_cases = [], []  # (parameter, value, expected outcome)
    for name in PARAMETERS:
        for direction in (-1, +1):
            bound = search_bound(name, direction)
            if bound.reason in (DOMAIN_EDGE, NOT_REACHED):
                continue
            kernel_cases += [(name, bound.last_viable, "viable"), (name, bound.first_failing, bound.reason)]
            # The two points of a bound lie 0.05 % apart, astride the kernel's transition; the adaptive solver's
            # own transition may sit a step's error away (about 0.1 %): it is asked 0.5 % of the value either side.
            middle, away = (bound.last_viable + bound.first_failing) / 2, 0.005 * abs(bound.last_viable)
            outward = np.sign(bound.first_failing - bound.last_viable)
            reference_cases += [
                (name, middle - outward * away, "viable"),
                (name, middle + outward * away, bound.reason),
            ]
    kernel = [_both(name, [value])[0][0] for name, value, _ in kernel_cases]
    with ProcessPoolExecutor(2) as pool:
        reference = list(pool.map(_reference, [_both(name, [value])[1][0] for name, value, _ in reference_cases]))
    expected = [c[2] for c in kernel_cases]
    assert len(kernel_cases) >= 20
    assert kernel == expected  # the search's own classifier
    assert reference == [c[2] for c in reference_cases], [
        (c, r) for c, r in zip(reference_cases, reference, strict=True) if c[2] != r
    ]
    assert set(expected) >= {"viable", "no_cycle", "self_reset", "not_resettable"}
