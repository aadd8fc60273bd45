"""deploy/cpgbot.service: the command it runs at boot is one ``cpgbot`` takes, and fit for the Black."""

import configparser
import shlex

import typer

from hardware.limits import check_io_every
from server.cli import app
from server.loop.config import check_frame_ms
from tests.server.helpers import ROOT


def _unit() -> configparser.ConfigParser:
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.optionxform = str  # systemd's keys are case-sensitive
    unit.read_string((ROOT / "deploy" / "cpgbot.service").read_text().replace("\\\n", " "))
    return unit


def _command(line: str) -> list[str]:
    argv = shlex.split(line)
    assert argv[0] == "/opt/cpgbot/.venv/bin/cpgbot"
    return argv[1:]


def test_the_unit_starts_a_serve_the_cli_accepts_stopped_reading_the_robot_every_8_ms_and_framing_every_20():
    unit = _unit()
    args = _command(unit["Service"]["ExecStart"])
    command = typer.main.get_command(app)
    context = command.commands["serve"].make_context("serve", args[1:])  # raises on an unknown or bad option
    params = context.params
    assert args[0] == "serve" and params["robot"] == "beaglebone"
    assert "--autostart" not in args  # the robot starts stopped
    assert check_io_every(params["io_every"]) == 16  # one Cortex-A8 core: by estimate 42 % of it at 16
    assert check_frame_ms(params["frame_ms"]) == 20.0  # the stream's default 50 Hz, half the frames' cost
    assert params["record"] is None  # no pyarrow on armhf: asked to record, the loop would refuse to start
    stop = _command(unit["Service"]["ExecStopPost"])
    command.commands["safe-stop"].make_context("safe-stop", stop[1:])
    assert stop[0] == "safe-stop" and unit["Service"]["Restart"] == "on-failure"
