"""Build step of the wheel: copy the MuJoCo scenes of the top-level ``models/`` folder (their
single source) into the built package as ``decm_mj/models/``, where an installed
``decm_mj.simulation.mjcf`` finds them. Everything else is configured in pyproject.toml."""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

MODELS = Path(__file__).resolve().parent / "models"


class BuildPyWithModels(build_py):
    """``build_py`` plus the copy of ``models/*.xml`` into ``<build>/decm_mj/models/``."""

    def run(self):
        super().run()
        if self.editable_mode:  # an editable install reads the repository's models/
            return
        target = Path(self.build_lib) / "decm_mj" / "models"
        target.mkdir(parents=True, exist_ok=True)
        files = sorted(MODELS.glob("*.xml"))
        if not files:
            raise RuntimeError(f"no MuJoCo scenes in {MODELS}: the wheel needs them")
        for path in files:
            self.copy_file(str(path), str(target / path.name))


setup(cmdclass={"build_py": BuildPyWithModels})
