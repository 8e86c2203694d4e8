"""Training and evaluating the ``learned`` Stage-1 pointer on the simulated cell's own labels.

- `skillpoint.pointer.scenes`: labelled Stage-1 images rendered from the simulator (the ground-truth
  pixels and visible masks of every name), with the gripper in view and parts held;
- `skillpoint.pointer.train`: the head trained on frozen trunk features, saved as a checkpoint
  (`skillpoint.perception.learned_pointer` loads and runs it);
- `skillpoint.pointer.evaluate`: PointBench's metric and the distance, wrong-part and missing rates on
  held-out scenes, beside the oracle + pointing-error rows.

The runtime pointer lives in `skillpoint.perception.learned_pointer` and needs none of this package.
"""
