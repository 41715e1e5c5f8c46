"""Gymnasium excavation environments on the ``sim`` granular simulator.

Importing the package registers the tasks' env ids (:data:`ENV_IDS`; idempotent)::

    import gymnasium as gym
    import gran_env  # noqa: F401

    env = gym.make("GranEnv/Excavate-v0")
"""

from gymnasium.envs.registration import WrapperSpec, register, registry

__version__ = "0.1.0"

#: Episode length of every env id, set at registration (TimeLimit truncates).
MAX_EPISODE_STEPS = 300

#: The registered ids: (config overrides, episode length) of each.
ENV_IDS: dict[str, tuple[dict, int]] = {
    "GranEnv/Excavate-v0": ({}, MAX_EPISODE_STEPS),
    "GranEnv/Excavate-v1": ({"observe_target": True}, MAX_EPISODE_STEPS),
    "GranEnv/Trench-v0": ({"task": "trench", "observe_target": True}, MAX_EPISODE_STEPS),
    "GranEnv/Level-v0": ({"task": "level", "observe_target": True, "action_mode": "spatial"}, MAX_EPISODE_STEPS),
}


def _register_envs() -> None:
    for env_id, (overrides, steps) in ENV_IDS.items():
        if env_id in registry:
            continue
        register(
            id=env_id,
            entry_point="gran_env.excavation_env:ExcavationEnv",
            max_episode_steps=steps,
            kwargs={"episode_steps": steps, **overrides},
            # above the TimeLimit: the time-left observation counts down over the limit gym.make applies
            additional_wrappers=(
                WrapperSpec("FollowTimeLimit", "gran_env.excavation_env:FollowTimeLimit", kwargs={}),
            ),
        )


_register_envs()

__all__ = ["ENV_IDS", "MAX_EPISODE_STEPS", "__version__"]
