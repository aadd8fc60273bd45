"""The ``cpgbot`` command line."""

from __future__ import annotations

import math
import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(help="cpgbot: a spiking CPG for a crawling voxel robot.", no_args_is_help=True,
                  add_completion=False, pretty_exceptions_enable=False)  # fmt: skip


@app.callback()
def _root() -> None:
    """cpgbot: a spiking CPG for a crawling voxel robot."""


class Circuit(StrEnum):
    latch = "latch"
    cpg = "cpg"
    reversible = "reversible"


def fail(message: str) -> None:
    """Print a one-line error for the user and exit with status 2 (bad input)."""
    typer.secho(f"Error: {message}", err=True, fg=typer.colors.RED)
    raise typer.Exit(code=2)


def _times(values: list[str]) -> list[float]:
    times: list[float] = []
    for value in values:
        for part in value.split(","):
            try:
                times.append(float(part))
            except ValueError:
                fail(f"--stimulus-at {part!r} is not a number of seconds")
    return times


@app.command()
def simulate(
    circuit: Annotated[Circuit, typer.Option(help="Which circuit to simulate.")],
    duration: Annotated[float, typer.Option(help="Model time to simulate (s).")],
    out: Annotated[Path, typer.Option(help="Folder for trace.parquet, spikes.csv and summary.json.")],
    dt: Annotated[float, typer.Option(help="Integration step (ms), 0 < dt <= 1.")] = 0.5,
    open_loop: Annotated[bool, typer.Option("--open-loop", help="Run without proprioceptive feedback.")] = False,
    stimulus_at: Annotated[list[str], typer.Option("--stimulus-at", help="Aversive stimulus time (s); repeat or "
                                                    "separate by commas. Reversible circuit only.")] = [],  # noqa: B006
    k_p: Annotated[float, typer.Option("--k-p", help="Proprioceptive gain (pA) for the simulated robot.")] = 150.0,
    plot: Annotated[Path | None, typer.Option(help="Also draw the circuit's figure to this PNG.")] = None,
) -> None:
    """Simulate a circuit (the rings drive the simulated robot) and write its trace, spikes and summary."""
    from rich.progress import Progress

    from server import figures
    from server.closed_loop import run_robot
    from server.simulation_files import SimulationOutput, write_simulation
    from snn.cells import ModelError
    from snn.protocols import run_protocol, validate_stimuli
    from snn.simulator import MAX_DT_MS

    times_s = _times(stimulus_at)
    if not math.isfinite(duration) or duration <= 0:
        fail(f"--duration {duration:g}: the model time to simulate must be a positive number of seconds")
    if not math.isfinite(dt) or not 0 < dt <= MAX_DT_MS:
        fail(f"--dt {dt:g}: the step must satisfy 0 < dt <= {MAX_DT_MS:g} ms")
    if not math.isfinite(k_p) or not 0 <= k_p <= 1000:
        fail(f"--k-p {k_p:g}: the feedback gain must satisfy 0 <= k_p <= 1000 pA")
    if plot is not None and plot.suffix.lower() != ".png":
        fail(f"--plot {plot}: the figure is written as PNG; give a file name ending in .png")
    if out.exists() and not out.is_dir():
        fail(f"--out {out} exists and is not a folder")
    duration_ms = duration * 1000.0
    stimuli_ms = [t * 1000.0 for t in times_s]
    try:
        validate_stimuli(circuit.value, duration_ms, stimuli_ms)
    except ModelError as error:
        fail(str(error))
    robot = circuit is not Circuit.latch
    settings = {"circuit": circuit.value, "duration_s": duration, "dt_ms": dt, "stimulus_at_s": sorted(times_s),
                "robot": "sim" if robot else None, "open_loop": open_loop if robot else None,
                "k_p_pA": k_p if robot and not open_loop else None}  # fmt: skip
    with Progress(transient=True, disable=not sys.stderr.isatty()) as progress:
        task = progress.add_task(f"simulating {circuit.value}", total=duration_ms)
        tick = lambda t: progress.update(task, completed=t)  # noqa: E731
        if robot:
            result = SimulationOutput.from_robot(run_robot(circuit.value, duration_ms, dt, stimuli_ms, open_loop,
                                                           k_p, on_progress=tick))  # fmt: skip
        else:
            record_every = max(1, round(0.1 / dt))
            settings["record_every_steps"] = record_every
            protocol = run_protocol(circuit.value, duration_ms, dt, stimuli_ms, record_every, on_segment=tick)
            result = SimulationOutput.from_protocol(protocol)
    info = write_simulation(result, out, settings)
    if plot is not None:
        plot.parent.mkdir(parents=True, exist_ok=True)
        if not robot:
            figures.latch_activity(protocol.result, plot, reset_at_ms=duration_ms / 2)
        elif open_loop:
            figures.open_vs_closed(result, None, plot)
        else:
            reference = SimulationOutput.from_robot(run_robot(circuit.value, min(duration_ms, 4000.0), dt,
                                                              open_loop=True))  # fmt: skip
            figures.open_vs_closed(reference, result, plot)
    period = info["period_ms"]
    speed = info.get("forward_speed_cm_per_min")
    typer.echo(f"{circuit.value} ({info['loop']} loop): {duration:g} s at dt = {dt:g} ms; modules "
               f"{'-'.join(info['module_sequence'][:12])}{'...' if len(info['module_sequence']) > 12 else ''}; "
               f"period {'n/a' if period is None else f'{period / 1000:.2f} s'}"
               f"{'' if speed is None else f'; forward speed {speed:.2f} cm/min'}; wrote {out}")  # fmt: skip


def main() -> None:
    app()


if __name__ == "__main__":
    main()
