"""The `skillpoint` command line.

Each command imports its stage lazily, so `skillpoint --help` starts fast and a command only needs the
dependencies it uses; the option groups (stage choices and model settings, loop settings, training
settings) are declared once, from the config dataclasses' fields (`skillpoint.cli.options`). Errors a
user can cause (`SkillpointError`) print one clear line and exit 2.

One module per sub-app: `app` (the Typer app, the entry point, the shared option groups),
`bench`, `data`, `pointer`, `robot`, `run`, `sim`, `skills`; `options` declares the option groups.
"""

import importlib

from skillpoint.cli.app import app, main

COMMAND_MODULES = ("bench", "sim", "data", "skills", "run", "pointer", "robot")
"""Importing a module registers its commands; ``skillpoint --help`` lists them in this order."""
for _name in COMMAND_MODULES:
    importlib.import_module(f"skillpoint.cli.{_name}")

__all__ = ["app", "main"]
