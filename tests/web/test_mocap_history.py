"""The Motion capture tab's list of the server's newest jobs."""

from web.mocap_history import NEWEST, chooser_options, chosen_job, history_markdown, job_label

DONE = {
    "id": "a1b2c3d4e5f6",
    "status": "done",
    "filename": "walk.mp4",
    "created": 1_800_000_000.0,
    "error": None,
    "summary": {"speed_cm_per_min": 2.9713, "speed_stderr": 0.21, "whole_cycles": 3},
}
FAILED = {
    "id": "ffff0000aaaa",
    "status": "failed",
    "filename": "x.mp4",
    "created": 1_800_000_100.0,
    "error": "no markers",
}
RUNNING = {"id": "0123456789ab", "status": "running", "filename": "<b>y</b>.mp4", "created": None, "summary": None}


def test_each_job_is_a_row_with_its_speed_its_failure_or_its_state_and_the_shown_one_stands_out():
    text = history_markdown([RUNNING, FAILED, DONE], shown=DONE["id"])
    rows = text.splitlines()[-3:]
    assert "running" in rows[0] and "&lt;b&gt;y&lt;/b&gt;.mp4" in rows[0]  # a file name is text, never markup
    assert "failed: no markers" in rows[1]
    assert "**+2.971 ± 0.210 cm/min over 3 cycles**" in rows[2] and "**walk.mp4**" in rows[2]
    assert "3 newest" in text
    assert history_markdown([], shown=None) == ""


def test_the_chooser_offers_the_newest_then_each_job_and_maps_a_label_back_to_its_job():
    options = chooser_options([FAILED, DONE])
    assert options[0] == NEWEST and len(options) == 3 and "walk.mp4" in options[2] and "a1b2c3d4" in options[2]
    assert chosen_job(job_label(DONE), [FAILED, DONE]) == DONE["id"]
    assert chosen_job(NEWEST, [FAILED, DONE]) is None
    assert chosen_job(job_label(DONE), [FAILED]) is None  # no longer listed: back to the newest
