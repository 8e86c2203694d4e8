"""The paper's experiments as harnesses (``skillpoint bench ...``).

- `skillpoint.bench.select`: experiment 1, primitive selection on scene packs (``bench select``).
- ``skillpoint.bench.execute``: experiment 2, full-task execution (``bench execute``).

Nothing is imported here, so ``import skillpoint.bench.select`` loads neither torch nor mujoco.
"""
