"""The main job (``python -m gran_env``) checks its output before it runs the episode."""

import sys

import gymnasium as gym
import pytest

from gran_env import __main__ as main_job


@pytest.fixture
def no_env(monkeypatch):
    """Fail the test if the main job builds an env (it must fail before the episode)."""

    def refuse(*args, **kwargs):
        pytest.fail("the main job built an env before it failed")

    monkeypatch.setattr(gym, "make", refuse)


@pytest.fixture
def no_moviepy(monkeypatch):
    """Make moviepy (the video extra) unimportable, and gymnasium's save_video load anew."""
    for module in ("moviepy", "moviepy.video.io.ImageSequenceClip"):
        monkeypatch.setitem(sys.modules, module, None)  # import raises ImportError
    monkeypatch.delitem(sys.modules, "gymnasium.utils.save_video", raising=False)


def test_video_without_the_video_extra_fails_before_the_episode(tmp_path, no_env, no_moviepy):
    with pytest.raises(gym.error.DependencyNotInstalled, match=r"moviepy.*gran-env\[video\]"):
        main_job.main(["--out", str(tmp_path / "videos"), "--max-steps", "2"])
    assert not (tmp_path / "videos").exists()


def test_video_with_the_video_extra_passes_the_check():
    pytest.importorskip("moviepy")
    from gymnasium.utils.save_video import save_video

    assert main_job.check_video_writer() is save_video


class ReachedTheEnv(Exception):
    """Raised by ``gym.make`` under the ``stop_at_env`` fixture: the main job got as far as the env."""


@pytest.fixture
def stop_at_env(monkeypatch):
    """Make ``gym.make`` raise :class:`ReachedTheEnv`."""

    def reached(*args, **kwargs):
        raise ReachedTheEnv

    monkeypatch.setattr(gym, "make", reached)


def test_no_video_needs_no_video_extra(stop_at_env, no_moviepy):
    """``--out ''`` skips the check: without moviepy the run still reaches the env."""
    with pytest.raises(ReachedTheEnv):
        main_job.main(["--out", "", "--max-steps", "2"])


def test_default_run_without_the_video_extra_writes_no_video_and_says_so(stop_at_env, no_moviepy, capsys):
    with pytest.raises(ReachedTheEnv):
        main_job.main(["--max-steps", "2"])
    assert 'no video: the video extra is not installed (pip install "gran-env[video]")' in capsys.readouterr().out


@pytest.mark.parametrize("name", ["episode.mp4", "episode.gif", "a_file"])
def test_bad_output_folder_is_a_usage_error_before_the_episode(tmp_path, capsys, no_env, name):
    (tmp_path / "a_file").write_text("")
    with pytest.raises(SystemExit) as done:
        main_job.main(["--out", str(tmp_path / name), "--max-steps", "2"])
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert "--out" in err and ("not a file name" in err or "a file, expected a folder" in err)
    assert not list(tmp_path.glob("*.mp4"))


def test_compile_notice_is_printed_only_when_the_start_is_slow(capsys):
    import time

    main_job.compile_notice(after=0.05).join()
    assert "compiling the simulator's numba kernels" in capsys.readouterr().err
    quick = main_job.compile_notice(after=0.5)
    quick.cancel()
    time.sleep(0.6)
    assert capsys.readouterr().err == ""
