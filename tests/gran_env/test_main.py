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


def test_mp4_without_the_video_extra_fails_before_the_episode(monkeypatch, tmp_path, no_env):
    for module in ("imageio_ffmpeg", "av"):
        monkeypatch.setitem(sys.modules, module, None)  # import raises ImportError
    with pytest.raises(gym.error.DependencyNotInstalled, match=r"imageio-ffmpeg.*gran-env\[video\]"):
        main_job.main(["--out", str(tmp_path / "episode.mp4"), "--max-steps", "2"])
    assert not (tmp_path / "episode.mp4").exists()


def test_mp4_with_the_video_extra_passes_the_check():
    pytest.importorskip("imageio_ffmpeg")
    main_job.check_video_writer()


@pytest.mark.parametrize("name", ["episode.avi", "missing/episode.gif"])
def test_bad_output_name_is_a_usage_error_before_the_episode(tmp_path, capsys, no_env, name):
    with pytest.raises(SystemExit) as done:
        main_job.main(["--out", str(tmp_path / name), "--max-steps", "2"])
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert "--out" in err and (".gif or .mp4" in err or "does not exist" in err)
