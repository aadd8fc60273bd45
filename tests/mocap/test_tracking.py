"""Motion capture on rendered videos: accuracy against ground truth, robustness, bad input."""

import numpy as np
import pytest

from mocap.analysis import centroid_track, fit_speed
from mocap.config import MocapConfig, MocapError
from mocap.pipeline import analyze_video
from tests.conftest import REAL_VIDEO
from tests.gait import scripted_gait

#: Half of 720p, for the tests of robustness (dropouts, occlusion, reversal): they do not need 720p's detail,
#: which the accuracy tests on "plain" keep, and they run in a third of the time.
HALF_720P = {"width": 640, "height": 360, "px_per_cm": 15.0, "origin_px": (190.0, 190.0)}


def rms_error_px(result, rendered):
    seen = rendered.visible & np.isfinite(result.tracks_px[:, :, 0])
    err = np.linalg.norm(result.tracks_px - rendered.px, axis=2)[seen]
    return float(np.sqrt(np.mean(err**2))), seen.sum() / rendered.visible.sum()


def true_speed(rendered, start_s=None, end_s=None):
    t = rendered.t_s
    inside = np.ones_like(t, bool) if start_s is None else (t >= start_s) & (t <= end_s)
    return fit_speed(t[inside], rendered.forward_cm[inside]).speed_cm_per_min


@pytest.fixture(scope="module")
def plain(render):
    rendered = render("plain")
    return rendered, analyze_video(rendered.video)


@pytest.mark.slow
def test_centroids_within_half_a_pixel(plain):
    rendered, result = plain
    rms, coverage = rms_error_px(result, rendered)
    assert result.status == "ok" and result.markers_found == 3
    assert coverage > 0.99 and rms < 0.5


def test_speed_within_two_percent(plain):
    rendered, result = plain
    truth = true_speed(rendered)
    assert 1.5 < truth < 6.0
    assert result.speed.speed_cm_per_min == pytest.approx(truth, rel=0.02)
    assert 0 < result.speed.stderr_cm_per_min < 0.05 * truth
    assert result.scale_cm_per_px == pytest.approx(1 / 30.0, rel=0.01)
    assert len(result.segments) == 1 and result.segments[0]["direction"] == "forward"
    # One direction over the whole clip: the segment is the headline (they disagreed, 2.802 against +2.971).
    assert result.segments[0]["speed_cm_per_min"] == result.speed.speed_cm_per_min


@pytest.mark.slow
def test_ten_percent_of_frames_dropped(render):
    rendered = render("dropped", duration_s=32.0, drop_fraction=0.10, seed=5, **HALF_720P)  # two gait cycles
    result = analyze_video(rendered.video)
    assert result.speed.speed_cm_per_min == pytest.approx(true_speed(rendered), rel=0.03)
    rms, _ = rms_error_px(result, rendered)
    assert rms < 0.5


@pytest.mark.slow
def test_marker_hidden_for_one_second_keeps_its_identity(render):
    rendered = render("hidden", duration_s=32.0, hide_marker=0, hide_from_s=12.0, hide_for_s=1.0, **HALF_720P)
    result = analyze_video(rendered.video)
    assert result.speed.speed_cm_per_min == pytest.approx(true_speed(rendered), rel=0.03)
    hidden = (rendered.t_s >= 12.0) & (rendered.t_s < 13.0)
    assert np.isnan(result.tracks_px[hidden, 0, 0]).mean() > 0.9
    after = rendered.t_s > 13.5
    err = np.linalg.norm(result.tracks_px[after] - rendered.px[after], axis=2)
    assert np.nanmax(err) < 1.5  # every marker still carries its own name


@pytest.mark.slow
def test_reversal_gives_two_segments_of_opposite_sign(render):
    rendered = render("reversal", reverse_at_s=30.0, **HALF_720P)
    result = analyze_video(rendered.video)
    forward, backward = result.segments
    assert forward["direction"] == "forward" and backward["direction"] == "backward"
    assert 25.0 < forward["end_s"] < 40.0
    for seg in (forward, backward):
        margin = min(1.0, 0.1 * (seg["end_s"] - seg["start_s"]))
        truth = true_speed(rendered, seg["start_s"] + margin, seg["end_s"] - margin)
        assert seg["speed_cm_per_min"] == pytest.approx(truth, rel=0.05)


def test_real_video_without_magenta_says_no_markers():
    result = analyze_video(REAL_VIDEO)
    assert result.status == "no_markers" and result.markers_found == 0
    assert result.message.startswith("no markers found in 60 frames (the markers' colour was not found")
    assert result.summary()["speed_cm_per_min"] is None


def test_only_two_markers_visible_is_reported(tmp_path):
    from mocap.render import RenderSettings, render_video

    t_s = np.arange(30) / 30.0
    markers = np.tile(np.array([[9.0, 3.0], [9.0, -3.0], [0.0, 0.0]]), (30, 1, 1))
    render_video(
        markers,
        t_s,
        tmp_path / "two.mp4",
        tmp_path / "two.csv",
        RenderSettings(hide_marker=2, hide_from_s=0.0, hide_for_s=10.0),
    )
    result = analyze_video(tmp_path / "two.mp4")
    assert result.status == "too_few_markers"
    assert "at most 2 magenta marker(s)" in result.message


def written(path, data):
    path.write_bytes(data)
    return path


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: p / "missing.mp4", "no such file"),
        (lambda p: p, "not a file"),
        (lambda p: written(p / "empty.mp4", b""), "the file is empty"),
        (lambda p: written(p / "noise.mp4", np.random.default_rng(0).bytes(50_000)), "not a video"),
    ],
)
def test_bad_files_give_clear_errors(tmp_path, make, message):
    with pytest.raises(MocapError, match=message):
        analyze_video(make(tmp_path))


def test_truncated_video_gives_a_clear_error(plain, tmp_path):
    rendered, _ = plain
    data = rendered.video.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(MocapError, match="not a video|no decodable frame"):
        analyze_video(cut)


def test_config_rejects_unknown_keys_and_bad_values(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[color]\nhue_minimum = 3\n")
    with pytest.raises(MocapError, match="unknown key 'hue_minimum' in \\[color\\]"):
        MocapConfig.load(path)
    path.write_text("[markers]\nneutral_positions_cm = [[0, 0], [1, 1]]\n")
    with pytest.raises(MocapError, match="three \\[x, y\\] pairs"):
        MocapConfig.load(path)
    path.write_text("[color]\nhue_min = 165\nhue_max = 8\n")
    assert MocapConfig.load(path).color.hue_ranges == [(165, 179), (0, 8)]


@pytest.mark.parametrize("leaving", [0, 1])
def test_a_front_marker_that_leaves_the_view_does_not_drag_the_centroid(leaving):
    # The bend moves the two front markers along the body in opposite directions: a centroid made from one of
    # them and the rear carried half its stroke of the gait's cycle (the phone clip's speed came out 3 % low).
    t_s = np.arange(0.0, 48.0, 1 / 30)
    tracks = scripted_gait(t_s)
    truth = tracks.mean(axis=1)
    seen = tracks.copy()
    seen[t_s > 20.0, leaving] = np.nan  # it walked out of the picture
    seen[t_s > 30.0, 1 - leaving] = np.nan  # and the other one after it
    error = np.abs(centroid_track(seen) - truth)[:, 0]
    assert error.max() < 0.01  # cm: the rear marker with its offset, not the gait


def test_the_speed_error_comes_from_whole_gait_cycles(plain):
    # The gait moves the robot in steps; a clip of several cycles quotes the spread of their speeds.
    rendered, result = plain
    summary = result.summary()
    truth = true_speed(rendered)
    assert summary["whole_cycles"] == 3 and summary["gait_period_s"] == pytest.approx(16.0, abs=0.3)
    assert summary["speed_stderr_from"] == "cycles" and summary["warnings"] == []
    assert np.allclose(summary["cycle_speeds_cm_per_min"], truth, rtol=0.02)
    assert 0 < summary["speed_stderr"] < 0.05 * truth


@pytest.mark.slow
def test_a_clip_shorter_than_two_gait_cycles_says_its_error_is_not_known(render):
    rendered = render("short", duration_s=20.0, **HALF_720P)  # one and a quarter cycles
    summary = analyze_video(rendered.video).summary()
    assert summary["whole_cycles"] < 2 and summary["speed_stderr_from"] == "regression"
    assert len(summary["warnings"]) == 1 and "fewer than 2" in summary["warnings"][0]
