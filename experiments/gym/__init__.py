"""Gymnasium environments of the testbed, registered on import as neuro_robot/Tracking-v0:

    gymnasium.make("experiments.gym:neuro_robot/Tracking-v0")
    gymnasium.make_vec("experiments.gym:neuro_robot/Tracking-v0", num_envs=N,
                       vectorization_mode="vector_entry_point")

The environments are in envs.py (on the fleet core of fleet.py, the task file of config.py) and
the adapter that runs a policy as a host controller in policy.py; README.md says what they
observe, act and are rewarded for.
"""

from gymnasium.envs.registration import register

ENV_ID = "neuro_robot/Tracking-v0"

register(
    id=ENV_ID,
    entry_point="experiments.gym.envs:TrackingEnv",
    vector_entry_point="experiments.gym.envs:TrackingVectorEnv",
)
