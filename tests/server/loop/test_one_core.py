"""The loop on a board with one core (a BeagleBone Black): it shares the core, so it neither keeps it to itself
nor spins away the web server's time."""

import os
import time

import httpx
import pytest

from server.settings import Settings
from tests.server.helpers import Server, wait_until


def test_the_spin_is_spent_only_where_the_loop_has_a_cpu_of_its_own():
    assert Settings(loop_cpu=None).spin_us == 20.0  # short: the core is everyone's
    assert Settings(loop_cpu=1).spin_us == 150.0
    assert Settings(loop_cpu=None, spin_us=40.0).spin_us == 40.0  # a choice the user made stays
    with pytest.raises(ValueError, match="spin_us"):
        Settings(spin_us=600.0)


@pytest.mark.slow
def test_a_server_confined_to_one_cpu_runs_its_loop_in_real_time_without_pinning_and_spins_briefly(tmp_path):
    # The server's own spin default (test servers otherwise never spin).
    server = Server(tmp_path, cpus={0}, env={"CPGBOT_SPIN_US": None})
    try:
        status = wait_until(lambda: (s := httpx.get(f"{server.url}/api/status").json())["state"] == "running" and s, 30)
        assert status, "the loop never ran"
        loop = status["loop"]
        assert loop["spin_us"] == 20.0
        assert loop["scheduling"].startswith("SCHED_FIFO") or loop["scheduling"].startswith("normal")
        assert "CPU" not in loop["scheduling"]  # not pinned: there is no other CPU for the rest to go to
        assert os.sched_getaffinity(server.loop_pid()) == {0}
        t0, model0 = time.monotonic(), status["sim_time_ms"]
        time.sleep(10.0)
        status = httpx.get(f"{server.url}/api/status").json()
        assert status["state"] == "running", status["fault"]
        model_s = (status["sim_time_ms"] - model0) / 1000.0
        assert model_s == pytest.approx(time.monotonic() - t0, rel=0.03)  # it kept time, sharing the core
    finally:
        server.stop()
