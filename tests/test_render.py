"""render_mode="rgb_array" / "human": the scope picture of gimbal_gym.scope, on the single
env, on the first instances of the vector env, and through Gymnasium's RecordVideo."""

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import gimbal_gym
from gimbal_gym import GimbalEnv, GimbalVectorEnv, OutOfRangeError
from gimbal_gym.policies import PID
from gimbal_gym.scope import _AXES, _ENVELOPE, _LABELS, _PANELS, _TEXT, HEIGHT, WIDTH, Scope

FAST = {"episode_seconds": 0.2}


def colour_mask(frame, colour):
    return (frame == np.array(colour, dtype=np.uint8)).all(axis=-1)


def test_metadata_and_modes():
    env = GimbalEnv("paper-step", render_mode="rgb_array")
    assert env.metadata["render_modes"][0] == "rgb_array"
    assert env.metadata["render_fps"] == 1000  # one frame per 1 ms step: real time
    assert GimbalEnv("paper-step", dt=5e-4).metadata["render_fps"] == 2000
    assert GimbalEnv("paper-step").render() is None
    venv = gym.make_vec(
        gimbal_gym.ENV_ID, 3, vectorization_mode="vector_entry_point", render_mode="rgb_array"
    )
    assert venv.render_mode == "rgb_array" and venv.metadata["render_fps"] == 1000
    with pytest.raises(OutOfRangeError, match="render_mode='ansi' is not supported"):
        GimbalEnv("paper-step", render_mode="ansi")
    with pytest.raises(OutOfRangeError, match="render_instances"):
        GimbalVectorEnv(2, render_mode="rgb_array", render_instances=3)


def test_human_mode_without_a_display_says_so(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(OutOfRangeError, match="needs a display"):
        GimbalEnv("paper-step", render_mode="human")
    # What this machine cannot do is not offered (gymnasium's check_env tries each mode).
    assert GimbalEnv("paper-step").metadata["render_modes"] == ["rgb_array"]
    assert GimbalEnv.metadata["render_modes"] == ["rgb_array", "human"]


@pytest.mark.filterwarnings("ignore:.*non-interactive:UserWarning")
def test_human_mode_shows_each_new_picture(monkeypatch):
    import matplotlib

    monkeypatch.setenv("DISPLAY", ":0")  # Window sees a display; Agg draws off-screen
    matplotlib.use("agg")
    env = GimbalEnv("paper-step", render_mode="human", **FAST)
    assert "human" in env.metadata["render_modes"]
    env.reset(seed=0)
    for _ in range(45):
        env.step(np.zeros(2, np.float32))
    assert env.render() is None
    window = env._window
    shown = window._image.get_array()
    assert shown.shape == (HEIGHT, WIDTH, 3)
    assert np.array_equal(shown, env._scope.frame(0))  # the latest picture, t = 40 ms
    env.close()
    assert env._window is None


def test_frames_are_redrawn_at_fifty_per_episode_second():
    env = GimbalEnv("paper-step", render_mode="rgb_array", **FAST)
    obs, _ = env.reset(seed=0)
    pid, frames, done = PID(), [], False
    while not done:
        obs, _, term, trunc, _ = env.step(pid(obs))
        frames.append(env.render())
        done = term or trunc
    assert len(frames) == 200
    first = frames[0]
    assert first.shape == (HEIGHT, WIDTH, 3) and first.dtype == np.uint8
    assert not first.flags.writeable
    # A new picture every 20 steps (20 ms), the same array in between.
    assert len({id(f) for f in frames}) == 200 // 20 + 1
    assert frames[18] is frames[0] and frames[19] is not frames[18]
    assert not np.array_equal(frames[0], frames[-1])


def test_the_picture_shows_the_signals_where_they_are():
    scope = Scope(1, 1e-3, u_max=10.0)
    for k in range(300):  # error at +half the envelope, 5 V on pitch, -5 V on yaw
        t = (k + 1) * 1e-3
        scope.record(
            np.array([t]),
            np.array([[0.01, 0.01]]),
            np.array([0.02]),
            np.array([[5.0, -5.0]]),
            np.array([[0.0, 0.0]]),
        )
    frame = scope.frame(0)
    height = (HEIGHT - 4 * 6) // 3
    column = 6 + round(0.3 / 0.5 * (WIDTH - 13))  # the newest sample, t = 0.3 s

    def row(panel, scaled):
        return 6 + panel * (height + 6) + round((height - 1) * (0.5 - 0.5 * scaled))

    # Error panel: span 1.2 x the envelope; the error line at 0.5/1.2 of it, inside the band.
    assert tuple(frame[row(0, 0.5 / 1.2), column - 5]) == _AXES[0]
    assert tuple(frame[row(0, 0.9 / 1.2), column - 5]) == _ENVELOPE
    assert tuple(frame[row(0, -0.9 / 1.2), column - 5]) == _ENVELOPE
    # Voltage panel: +-1.05 u_max; pitch at +5 V, yaw at -5 V.
    assert tuple(frame[row(1, 5 / 10.5), column - 5]) == _AXES[0]
    assert tuple(frame[row(1, -5 / 10.5), column - 5]) == _AXES[1]
    # Nothing is drawn right of the newest sample while the window is not full.
    assert not colour_mask(frame[:, column + 2 : WIDTH - 6], _AXES[0]).any()
    # A new episode (the clock went back) starts the picture over.
    scope.record(
        np.array([1e-3]), np.zeros((1, 2)), np.array([0.02]), np.zeros((1, 2)), np.zeros((1, 2))
    )
    assert scope.count[0] == 1


def test_each_panel_names_its_signal_over_the_traces():
    scope = Scope(1, 1e-3, u_max=10.0)
    for k in range(300):  # every trace at the top of its panel, through the labels
        scope.record(
            np.array([(k + 1) * 1e-3]),
            np.array([[1.0, 1.0]]),
            np.array([0.02]),
            np.array([[10.0, 10.0]]),
            np.array([[1.0, 1.0]]),
        )
    frame = scope.frame(0)
    for (top, _), label in zip(_PANELS, _LABELS, strict=True):
        box = frame[top + 4 : top + 14, 12 : 12 + 8 * len(label)]
        # Each glyph has at least 5 of its 15 cells lit, each cell 2x2 pixels.
        assert colour_mask(box, _TEXT).sum() >= 4 * 5 * len(label.replace(" ", "")), label
    legend = frame[10:20, 12 + 8 * (len(_LABELS[0]) + 1) : WIDTH // 2]
    assert colour_mask(legend, _AXES[0]).any() and colour_mask(legend, _AXES[1]).any()


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_vector_env_pictures_of_the_first_instances(mode):
    venv = GimbalVectorEnv(
        4,
        "paper-step-dr",
        autoreset_mode=mode,
        render_mode="rgb_array",
        render_instances=2,
        **FAST,
    )
    twin = GimbalEnv("paper-step-dr", render_mode="rgb_array", **FAST)
    obs, _ = venv.reset(seed=3)
    twin_obs, _ = twin.reset(seed=4)  # instance 1 of the vector env
    pid, twin_pid = PID(), PID()
    for k in range(230):  # through the first episode end
        obs, _, term, trunc, _ = venv.step(pid(obs, reset_mask=None))
        ended = term | trunc
        frames = venv.render()
        assert isinstance(frames, tuple) and len(frames) == 2
        if mode == AutoresetMode.DISABLED and ended.any():
            obs, _ = venv.reset(options={"reset_mask": ended})
        if k < 150:  # instance 1 draws what the single env seeded 4 draws
            twin_obs, *_ = twin.step(twin_pid(twin_obs))
            assert np.array_equal(frames[1], twin.render())


def test_record_video_writes_a_real_time_video(tmp_path):
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo
    from moviepy import VideoFileClip

    env = RecordVideo(
        gym.make(gimbal_gym.ENV_ID, scenario="paper-sine", render_mode="rgb_array", **FAST),
        str(tmp_path / "videos"),
        episode_trigger=lambda episode: True,
        disable_logger=True,
    )
    obs, _ = env.reset(seed=0)
    pid, done = PID(), False
    while not done:
        obs, _, term, trunc, _ = env.step(pid(obs))
        done = term or trunc
    env.close()
    (video,) = (tmp_path / "videos").glob("*.mp4")
    clip = VideoFileClip(str(video))
    assert clip.size == [WIDTH, HEIGHT]
    assert clip.duration == pytest.approx(0.2, abs=0.02)  # 200 steps of 1 ms, at 1000 fps
    clip.close()


def test_record_episode_example_writes_the_video_and_the_gif(tmp_path):
    pytest.importorskip("moviepy")
    import imageio.v3 as iio

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
    import record_episode

    gif = tmp_path / "episode.gif"
    argv = ["--episode-seconds", "0.3", "--out", str(tmp_path / "video"), "--gif", str(gif)]
    record_episode.main([*argv, "--gif-seconds", "0.1"])
    assert (tmp_path / "video" / "rl-video-episode-0.mp4").stat().st_size > 0
    frames = iio.imread(gif, index=None)
    assert frames.shape[0] == 5 and frames.shape[1:3] == (HEIGHT, WIDTH)
