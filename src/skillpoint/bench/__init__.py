"""The paper's experiments as harnesses (``skillpoint bench ...``).

- `skillpoint.bench.select`: experiment 1, primitive selection on scene packs (``bench select``).
  `skillpoint.bench.select_table`: its table (cells of k/n trials), as JSON, rich and Markdown.
- ``skillpoint.bench.execute``: experiment 2, full-task execution (``bench execute``).

Nothing is imported here, so ``import skillpoint.bench.select`` loads neither torch nor mujoco.
"""
