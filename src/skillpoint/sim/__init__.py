"""The simulated gear-assembly cell (MuJoCo) and its Gymnasium registration.

Importing this package sets ``MUJOCO_GL=egl`` unless the user chose a backend, since offscreen
rendering is all the project needs and EGL works on CPU-only machines (Mesa). It registers
``skillpoint/GearAssembly-v0`` (600-step `TimeLimit`); ``gymnasium.make(ENV_ID, task="gear-1")``
passes keyword arguments through to `EnvConfig`.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym

ENV_ID = "skillpoint/GearAssembly-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="skillpoint.sim.env:GearAssemblyEnv", max_episode_steps=600)
