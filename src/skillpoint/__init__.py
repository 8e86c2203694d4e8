"""skillpoint: VLM-driven skill selection for robotic assembly.

A pointing model marks the parts on three images (object, current, goal), a reasoning model picks the
next primitive skill and the marker IDs it acts on, the robot moves near that marker, and a learned
policy performs the skill. See DESIGN in the repository for the architecture.
"""

__version__ = "0.1.0"
