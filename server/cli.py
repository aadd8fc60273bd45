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
    plot: Annotated[Path | None, typer.Option(help="Also draw the module-activity figure to this PNG.")] = None,
) -> None:
    """Simulate a circuit and write its trace, spikes and summary."""
    from rich.progress import Progress

    from server import figures
    from server.simulation_files import write_simulation
    from snn.cells import ModelError
    from snn.protocols import run_protocol
    from snn.simulator import MAX_DT_MS

    times_s = _times(stimulus_at)
    if not math.isfinite(duration) or duration <= 0:
        fail(f"--duration {duration:g}: the model time to simulate must be a positive number of seconds")
    if not math.isfinite(dt) or not 0 < dt <= MAX_DT_MS:
        fail(f"--dt {dt:g}: the step must satisfy 0 < dt <= {MAX_DT_MS:g} ms")
    if plot is not None and plot.suffix.lower() != ".png":
        fail(f"--plot {plot}: the figure is written as PNG; give a file name ending in .png")
    if out.exists() and not out.is_dir():
        fail(f"--out {out} exists and is not a folder")
    duration_ms = duration * 1000.0
    record_every = max(1, round(0.1 / dt))
    try:
        with Progress(transient=True, disable=not sys.stderr.isatty()) as progress:
            task = progress.add_task(f"simulating {circuit.value}", total=duration_ms)
            run = run_protocol(circuit.value, duration_ms, dt, [t * 1000.0 for t in times_s], record_every,
                               on_segment=lambda t: progress.update(task, completed=t))  # fmt: skip
    except ModelError as error:
        fail(str(error))
    settings = {"circuit": circuit.value, "duration_s": duration, "dt_ms": dt, "open_loop": True,
                "stimulus_at_s": sorted(times_s), "record_every_steps": record_every}  # fmt: skip
    if circuit is not Circuit.latch and not open_loop:
        typer.echo("note: closed loop needs the simulated robot, which is not built yet; running open loop", err=True)
    info = write_simulation(run, out, settings)
    if plot is not None:
        plot.parent.mkdir(parents=True, exist_ok=True)
        if circuit is Circuit.latch:
            figures.latch_activity(run.result, plot, reset_at_ms=duration_ms / 2)
        else:
            figures.ring_activity(run.result, plot, tuple(t for t, _ in run.stimuli))
    period = info["period_ms"]
    typer.echo(f"{circuit.value}: {duration:g} s at dt = {dt:g} ms; modules {'-'.join(info['module_sequence'][:12])}"
               f"{'...' if len(info['module_sequence']) > 12 else ''}; period "
               f"{'n/a' if period is None else f'{period:.1f} ms'}; wrote {out}")  # fmt: skip


def main() -> None:
    app()


if __name__ == "__main__":
    main()
