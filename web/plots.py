"""uPlot data and options for the dashboard's plots, computed from the frame history.

The x axes are rolling windows of model time in seconds before the newest
frame (-W to 0), with a fixed range: uPlot would format plain numbers as dates
unless the x scale says ``time: false``, and viser keeps auto-ranged x scales
relative to earlier data, which misplaces plots that were hidden in a tab.
"""

from __future__ import annotations

import math

import numpy as np

CELL_COLORS = {"E1": "#d9480f", "E2": "#1971c2", "I": "#2f9e44"}
ACTUATOR_COLORS = ("#e8590c", "#1c7ed6", "#f08c00", "#7048e8")
#: A spike is drawn as a peak at this voltage (mV): frames sample v every 10 ms, far slower than a spike.
SPIKE_PEAK_MV = 30.0
VOLTAGE_WINDOW_S = 2.0
SLOW_WINDOW_S = 60.0
#: The windows (s) the page offers for the voltage plots and for the raster and extensions (the history is 120 s).
VOLTAGE_WINDOWS_S = (1.0, 2.0, 5.0, 10.0)
SLOW_WINDOWS_S = (15.0, 30.0, 60.0, 120.0)
LATENESS_WINDOW_S = 120.0
#: Most points per series sent for the long windows.
MAX_POINTS = 600


def x_scale(window_s: float) -> dict:
    return {"x": {"time": False, "range": (-window_s, 0.0)}}


def ago(t_s: np.ndarray) -> np.ndarray:
    """Times relative to the newest one (s, <= 0)."""
    return t_s - t_s[-1]


def axes(y_label: str, y_size: int = 44, x_label: str = "s before the newest frame") -> tuple[dict, dict]:
    """A labelled x axis (its unit) and a labelled y axis."""
    return (
        {"label": x_label, "size": 40, "labelSize": 14, "space": 60},
        {"label": y_label, "size": y_size, "labelSize": 14},
    )


#: Legends name the series only while the plots run; live values under the cursor would crowd the narrow panel.
LEGEND = {"live": False}
#: Frozen plots show the values under the cursor: the reason to freeze them is to read them.
LEGEND_FROZEN = {"live": True}


def voltage_options(module: str, window_s: float = VOLTAGE_WINDOW_S) -> dict:
    series = [{"label": "t - now (s)"}] + [
        {"label": f"{module}.{c}", "stroke": CELL_COLORS[c], "width": 1.25} for c in ("E1", "E2", "I")
    ]
    series += event_series()
    return {
        "series": tuple(series),
        "scales": voltage_scales(window_s),
        "legend": LEGEND,
        "axes": axes("mV", 44),
    }


#: The chosen-cells plot's series colours, one per slot.
CHOSEN_COLORS = ("#e8590c", "#1971c2", "#2f9e44")
CHOSEN_SLOTS = 3


def voltage_scales(window_s: float) -> dict:
    return x_scale(window_s) | {"y": {"range": (-90.0, 40.0)}}


def chosen_cells_options(labels: list[str], window_s: float = VOLTAGE_WINDOW_S) -> dict:
    """Membrane potentials of cells the user picks by name (any of the network's, muscles and stimuli too)."""
    series = [{"label": "t - now (s)"}] + [
        {"label": label, "stroke": CHOSEN_COLORS[k % len(CHOSEN_COLORS)], "width": 1.25}
        for k, label in enumerate(labels)
    ]
    series += event_series()
    return {
        "series": tuple(series),
        "scales": voltage_scales(window_s),
        "legend": LEGEND,
        "axes": axes("mV", 44),
    }


def default_chosen_cells(labels: list[str]) -> list[str]:
    """What the chosen-cells plot starts with: the stimulus neurons the button drives, then a muscle cell."""
    first = [c for c in STIMULUS_CELLS if c in labels] + [c for c in labels if c.startswith("ext")][:1]
    rest = [c for c in labels if c not in first]
    return (first + rest)[:CHOSEN_SLOTS]


def voltage_data(rows: dict, cells: list[int]) -> tuple[np.ndarray, ...]:
    """Time and the three voltages of one module, each spike since the previous frame shown as a peak."""
    traces = [np.where(rows["spiked"][:, c], SPIKE_PEAK_MV, rows["v"][:, c]) for c in cells]
    return (ago(rows["t_s"]), *traces)


#: Forward modules in warm colours, the reverse ring's (rA..rD) in cool ones: A and rA must not look alike.
FORWARD_COLORS = ("#c92a2a", "#e8590c", "#f59f00", "#a61e4d")
REVERSE_COLORS = ("#1864ab", "#0c8599", "#5f3dc4", "#2b8a3e")
STIMULUS_COLOR = "#fa5252"
#: The sensory neurons whose spikes mark a stimulus on the raster.
STIMULUS_CELLS = ("aversive", "aversive_r")
#: Most spike rows sent to the raster (60 s of a module firing every 20 ms is 3000).
MAX_SPIKE_ROWS = 6000


def module_color(module: str, index: int) -> str:
    """The module's colour on every plot: warm for the forward ring, cool for the reverse one."""
    palette = REVERSE_COLORS if module.startswith("r") else FORWARD_COLORS
    return palette[index % len(palette)]


def marks_series(label: str, color: str, size: float) -> dict:
    """A uPlot series drawn as marks of ``size`` px, no line between them."""
    # uPlot joins a series' points across NaN (viser sends typed arrays, which have no null): a line would cross
    # every gap in the data.
    return {
        "label": label,
        "stroke": "rgba(0,0,0,0)",
        "points": {"show": True, "size": size, "width": 0.5, "fill": color, "stroke": color},
    }


#: Operator actions (start, stop, reset, k_p, PWM limit, stimulus) and faults, marked on the plots of model time.
EVENT_COLOR = "#74b816"  # lime: no module, axis or text is drawn in it, on light or dark
FAULT_COLOR = "#e03131"
#: Where the marks sit on the voltage plots (mV; above a spike's peak) and on the extension plot.
EVENT_MARK_MV = 36.0
EVENT_MARK_EXTENSION = 1.02


def event_series() -> list[dict]:
    """The two series every plot of model time ends with: operator actions, then faults (larger, red)."""
    return [marks_series("operator action", EVENT_COLOR, 8.0), marks_series("fault", FAULT_COLOR, 12.0)]


def with_events(
    data: tuple[np.ndarray, ...], t_newest_s: float, events: list[dict], height: float, clock: str = "t_ms"
) -> tuple:
    """``data`` (x in s before its newest point, at ``t_newest_s``, then its series) with the events in its
    window added as marks at ``height``: two more series (operator actions, faults), NaN at the data's times and
    the data's series NaN at the events' (uPlot draws every series over one x, which must rise).

    ``clock`` is what x counts: ``t_ms`` model time (the plots of frames) or ``unix_s`` the wall clock (the
    lateness and camera plots; the robot's clock, the dashboard's own when it runs on the robot)."""
    x = data[0]
    scale = 1000.0 if clock == "t_ms" else 1.0
    times = np.array([e.get(clock, np.nan) / scale - t_newest_s for e in events], float)
    faults = np.array([e.get("kind") == "fault" for e in events], bool)
    inside = np.isfinite(times) & (times >= (x[0] if len(x) else 0.0)) & (times <= 0.0)
    times, faults = times[inside], faults[inside]
    n, m = len(x), len(times)
    nothing = np.full(n, np.nan)
    marks = np.full(m, height)
    columns = [np.concatenate([x, times])]
    columns += [np.concatenate([np.asarray(series, float), np.full(m, np.nan)]) for series in data[1:]]
    columns += [
        np.concatenate([nothing, np.where(faults, np.nan, marks)]),
        np.concatenate([nothing, np.where(faults, marks, np.nan)]),
    ]
    order = np.argsort(columns[0], kind="stable")
    return tuple(column[order] for column in columns)


def activity_options(modules: list[str], window_s: float = SLOW_WINDOW_S) -> dict:
    """A spike raster: one row per module (named on the axis, the first at the top), stimuli above them, then
    the operator's actions and faults."""
    n = len(modules)
    forward = [m for m in modules if not m.startswith("r")]
    reverse = [m for m in modules if m.startswith("r")]
    colors = {m: module_color(m, group.index(m)) for group in (forward, reverse) for m in group}

    # Marks: a line would run between a module's bursts; the axis names the rows, so the legend is left out.
    series = [
        {"label": "t - now (s)"},
        *(marks_series(m, colors[m], 5.0) for m in modules),
        marks_series("stimulus", STIMULUS_COLOR, 10.0),
        *event_series(),
    ]
    rows = tuple(float(k) for k in range(n + 2))
    names = tuple(reversed(modules)) + ("stimulus", "events")
    x_axis, y_axis = axes("", 72)
    y_axis = {k: v for k, v in y_axis.items() if k != "label"} | {"splits": rows, "values": names}
    return {
        "series": tuple(series),
        "scales": activity_scales(n, window_s),
        "legend": {"show": False},
        "axes": (x_axis, y_axis),
    }


def activity_scales(n_modules: int, window_s: float) -> dict:
    return x_scale(window_s) | {"y": {"range": (-0.6, n_modules + 1.6)}}


def block_reduce(rows: dict, max_points: int = MAX_POINTS) -> tuple[np.ndarray, int]:
    """The first row of each block of k rows, k chosen so at most ``max_points`` remain, and k."""
    n = len(rows["t_s"])
    k = max(1, int(np.ceil(n / max_points)))
    return np.arange(0, (n // k) * k, k), k


def activity_data(rows: dict, module_cells: list[list[int]], stimulus_cells: list[int]) -> tuple[np.ndarray, ...]:
    """The raster's series: per module, its row's height at each frame in which one of its latch cells (E1, E2)
    spiked, and the stimulus row's where a stimulus neuron spiked; NaN elsewhere.

    Only frames with a spike are sent (and the window's ends), so no spike is lost to decimation and a module
    is drawn at exactly the times it fired: a burst as a bar of dots, fast cycling as separate marks.
    """
    spiked = rows["spiked"]
    n = len(module_cells)
    fired = np.zeros((len(spiked), n + 1), bool)
    for j, cells in enumerate(module_cells):
        fired[:, j] = spiked[:, cells].any(axis=1)
    if stimulus_cells:
        fired[:, n] = spiked[:, stimulus_cells].any(axis=1)
    keep = np.flatnonzero(fired.any(axis=1))[-MAX_SPIKE_ROWS:]
    keep = np.unique(np.concatenate([[0], keep, [len(spiked) - 1]])) if len(spiked) else keep
    heights = np.array([n - 1 - j for j in range(n)] + [n], float)
    traces = np.where(fired[keep], heights, np.nan)
    return (ago(rows["t_s"])[keep], *[traces[:, j] for j in range(n + 1)])


def extension_scales(window_s: float) -> dict:
    return x_scale(window_s) | {"y": {"range": (-0.05, 1.07)}}


def extension_options(window_s: float = SLOW_WINDOW_S) -> dict:
    series = [{"label": "t - now (s)"}] + [
        {"label": f"z{i + 1}", "stroke": ACTUATOR_COLORS[i], "width": 1.5} for i in range(4)
    ]
    series += event_series()
    return {
        "series": tuple(series),
        "scales": extension_scales(window_s),
        "legend": LEGEND,
        "axes": axes("extension", 44),
    }


def extension_data(rows: dict) -> tuple[np.ndarray, ...]:
    idx, _ = block_reduce(rows)
    return (ago(rows["t_s"])[idx], *[rows["positions"][idx, i].astype(np.float64) for i in range(4)])


#: The lateness plot's floor (µs): a log scale needs positive values, and below this a wake-up is on time.
LATENESS_FLOOR_US = 1.0
#: The lateness plot's event marks lie at this multiple of the window's max, above every line.
LATENESS_MARKS_AT = 2.0


def lateness_options() -> dict:
    """Log y scale: p50 (a few µs), p99 (tens) and the window's max (up to ms) stay readable together."""
    series = (
        {"label": "wall time - now (s)"},
        {"label": "p50", "stroke": "#2f9e44", "width": 1.5},
        {"label": "p99", "stroke": "#f08c00", "width": 1.5},
        {"label": "max", "stroke": "#862e9c", "width": 1},  # not the faults' red
        *event_series(),
    )
    return {
        "series": series,
        "scales": x_scale(LATENESS_WINDOW_S) | {"y": {"distr": 3, "log": 10}},
        "legend": LEGEND,
        "axes": axes("lateness (µs, log)", 60, "s before now (wall clock)"),
    }


def lateness_marks_us(data: tuple[np.ndarray, ...]) -> float:
    """Where (µs) the events are marked on the lateness plot: ``LATENESS_MARKS_AT`` times the window's max."""
    return LATENESS_MARKS_AT * float(np.max(data[3]))


def lateness_scales(data: tuple[np.ndarray, ...]) -> dict:
    """The y range (µs) for ``lateness_data``'s series (floored, so positive): from the decade under the lowest
    p50 to the decade over the event marks, so that neither the max nor a mark lies on the plot's top edge."""
    # uPlot's own log range ends at the decade over the max: a 100 ms stall measured 99.98 ms was drawn on the
    # border, half clipped, where nobody could see it (seen: a third of 100 ms stalls end just under 1e5 µs).
    low = 10.0 ** math.floor(math.log10(float(np.min(data[1]))))
    high = 10.0 ** math.ceil(math.log10(lateness_marks_us(data)))
    return x_scale(LATENESS_WINDOW_S) | {"y": {"distr": 3, "log": 10, "range": (low, high)}}


def lateness_data(samples: np.ndarray) -> tuple[np.ndarray, ...]:
    """Rows (wall time s, p50, p99, max µs) as the plot's series, each at least ``LATENESS_FLOOR_US``."""
    return (ago(samples[:, 0]), *(np.maximum(samples[:, i], LATENESS_FLOOR_US) for i in range(1, 4)))


SPEED_WINDOW_S = 120.0
SPEED_COLOR = "#1971c2"


def speed_options() -> dict:
    """The live camera's forward speed (cm/min) over the last two minutes of wall time."""
    # Marks: the speed is unknown (NaN) while the markers are lost, and a line across that gap would show a speed
    # nobody measured.
    return {
        "series": ({"label": "wall time - now (s)"}, marks_series("forward speed", SPEED_COLOR, 3.0), *event_series()),
        "scales": x_scale(SPEED_WINDOW_S),
        "legend": LEGEND,
        "axes": axes("cm/min", 50, "s before now (wall clock)"),
    }


def speed_data(samples: np.ndarray) -> tuple[np.ndarray, ...]:
    """Rows (wall time s, speed cm/min or NaN while unknown) as the plot's series."""
    return ago(samples[:, 0]), samples[:, 1]
