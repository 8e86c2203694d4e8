import pytest

from skillpoint.sim.env import EnvConfig, GearAssemblyEnv


@pytest.fixture
def small_env():
    """A 3-gear env with tiny images, closed after the test."""
    env = GearAssemblyEnv(EnvConfig(task="gear-3-shuffled", scene_size=(160, 160), policy_size=(32, 32)))
    yield env
    env.close()


@pytest.fixture
def blind_env():
    """A 3-gear env that renders no policy images (fast scripted rollouts)."""
    env = GearAssemblyEnv(EnvConfig(task="gear-3", render_policy_cameras=False, scene_size=(64, 64)))
    yield env
    env.close()
