"""The compiled cell of every registered task is byte-identical to its golden MJCF.

A refactor of `sim/scene.py` must not change the model: `build_spec(...).to_xml()` of each task's
scene is hashed against the value computed before the change (MuJoCo 3.17.0). A deliberate change of
the cell updates these hashes in the same commit, with the reason. Another MuJoCo may print the XML
differently, so the hashes are checked on 3.17.0 only: CI pins it (.ci/constraints.txt) and fails if
it installed another; a developer with another MuJoCo sees them skipped.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import mujoco
import pytest

from skillpoint.sim.env import EnvConfig
from skillpoint.sim.scene import build_spec
from skillpoint.sim.tasks import TASKS

GOLDEN_SHA256 = {
    "gear-1": "3cbb43998cf75a506f60d1a9e65090385066de751acc378445bc4a36cb1190d2",
    "gear-2": "74dc647eb2c1f11baa26cac4c0f4ca064b48d8d47ffb93ef6a31e251735bf6d4",
    "gear-3": "139a535963723bc346180555616e9f1e02a39078d0616f01065e906789f987ba",
    "gear-3-shuffled": "139a535963723bc346180555616e9f1e02a39078d0616f01065e906789f987ba",
    "gear-3-distractor": "c89f9f7cd270d70188217adf21c5eb01efd9a806562ca69d161cc977e04cdc6f",
    "gear-3-misplaced": "012e15ebaef2da188b6646c08126220e9854d82ab4c2200c70e38583fde3cde1",
    "gear-3-stacked": "97eae24b1a124a081c85ac9c88c0632f0faa99c0218c6434bdbbe99446967ab9",
}
ROOT = Path(__file__).parents[2]
GOLDEN_MUJOCO = "3.17.0"
"""The MuJoCo version the hashes were computed with (another version may print the XML differently)."""


def test_every_registered_task_has_a_golden_hash():
    assert set(GOLDEN_SHA256) == set(TASKS)


def test_ci_runs_the_golden_mujoco():
    """CI installs MuJoCo GOLDEN_MUJOCO (.ci/constraints.txt), so there the golden tests never skip."""
    pins = (ROOT / ".ci" / "constraints.txt").read_text()
    assert f"mujoco=={GOLDEN_MUJOCO}" in pins.split()
    if os.environ.get("CI"):
        assert mujoco.__version__ == GOLDEN_MUJOCO, f"CI installed MuJoCo {mujoco.__version__}"


@pytest.mark.skipif(mujoco.__version__ != GOLDEN_MUJOCO, reason=f"golden MJCF from MuJoCo {GOLDEN_MUJOCO}")
@pytest.mark.parametrize("task", sorted(TASKS))
def test_mjcf_is_byte_identical_to_the_golden(task: str):
    spec = build_spec(EnvConfig(task=task).scene_config())
    spec.compile()
    xml = spec.to_xml()
    assert hashlib.sha256(xml.encode()).hexdigest() == GOLDEN_SHA256[task]
