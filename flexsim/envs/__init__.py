"""Gymnasium environments of the flexible arm (``pip install "flexsim[gym]"``, Gymnasium 1.x).

Importing this package registers them, with string entry points (the environment's own module,
MuJoCo and the suite load only when one is made)::

    import gymnasium as gym
    import flexsim.envs  # noqa: F401  (registers flexsim/FlexibleArm-v0)

    env = gym.make("flexsim/FlexibleArm-v0")                       # one arm
    envs = gym.make_vec("flexsim/FlexibleArm-v0", num_envs=16,     # 16 arms in lock-step
                        vectorization_mode="vector_entry_point")

or, without the import, ``gym.make("flexsim.envs:flexsim/FlexibleArm-v0")``. See
:class:`~flexsim.envs.flexible_arm.FlexibleArmEnv` for the spaces, the reward and the options, and
:class:`~flexsim.envs.vector.FlexibleArmVectorEnv` for the vector form.

flexsim itself never imports this package: ``flexsim --help`` and every command run without
Gymnasium.
"""

from gymnasium.envs.registration import register

__all__ = ["ENV_ID"]

#: The single-arm environment's id.
ENV_ID = "flexsim/FlexibleArm-v0"

register(id=ENV_ID, entry_point="flexsim.envs.flexible_arm:FlexibleArmEnv",
         vector_entry_point="flexsim.envs.vector:FlexibleArmVectorEnv")
