"""Build hook: ship the default MJCF models inside the package.

``models/`` at the top level stays the source (the demos, tests and README point at it);
a wheel gets a copy as ``iclsafe/models/`` so that a non-editable ``pip install .`` runs every
scenario by name. ``iclsafe.scenarios.scenario.MODELS_DIR`` looks there first, then in the
checkout. Everything else is in ``pyproject.toml``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

SOURCE = Path(__file__).resolve().parent / "models"


class BuildPyWithModels(build_py):
    """``build_py`` that also copies ``models/*.xml`` and their licences (``models/LICENSE.*``) to
    ``<build>/iclsafe/models/`` (not for editable installs)."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return  # an editable install reads the checkout's models/ directly
        target = Path(self.build_lib) / "iclsafe" / "models"
        target.mkdir(parents=True, exist_ok=True)
        for path in sorted([*SOURCE.glob("*.xml"), *SOURCE.glob("LICENSE.*")]):
            shutil.copy2(path, target / path.name)


setup(cmdclass={"build_py": BuildPyWithModels})
