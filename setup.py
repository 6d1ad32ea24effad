"""Build hook: ship the scenario files of ``scenarios/`` inside the package.

The repository keeps the scenarios at its root (``scenarios/*.toml``, where the
README and the tests name them).  A wheel carries a copy of them as package
data in ``fdsim/scenarios/``, so that an installed fdsim finds its shipped
scenarios by name (``fdsim mdf vehicle``, ``fdsim reproduce``) without the
repository.
"""
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent


class BuildWithScenarios(build_py):
    def run(self):
        super().run()
        target = Path(self.build_lib) / "fdsim" / "scenarios"
        target.mkdir(parents=True, exist_ok=True)
        for src in sorted((ROOT / "scenarios").glob("*.toml")):
            self.copy_file(str(src), str(target / src.name))


setup(cmdclass={"build_py": BuildWithScenarios})
