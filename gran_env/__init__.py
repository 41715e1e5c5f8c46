"""Gymnasium excavation environments on the ``sim`` granular simulator.

Importing the package registers ``GranEnv/Excavate-v0`` (idempotent)::

    import gymnasium as gym
    import gran_env  # noqa: F401

    env = gym.make("GranEnv/Excavate-v0")
"""

from gymnasium.envs.registration import WrapperSpec, register, registry

__version__ = "0.1.0"

#: Episode length set at registration (TimeLimit truncates).
MAX_EPISODE_STEPS = 300


def _register_envs() -> None:
    if "GranEnv/Excavate-v0" in registry:
        return
    register(
        id="GranEnv/Excavate-v0",
        entry_point="gran_env.excavation_env:ExcavationEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
        kwargs={"episode_steps": MAX_EPISODE_STEPS},
        # above the TimeLimit: the time-left observation counts down over the limit gym.make applies
        additional_wrappers=(
            WrapperSpec("FollowTimeLimit", "gran_env.excavation_env:FollowTimeLimit", kwargs={}),
        ),
    )


_register_envs()

__all__ = ["MAX_EPISODE_STEPS", "__version__"]
