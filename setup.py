"""The build ships the repository's top-level conf/ and sweeps/ inside the package, as
qnav/_data/conf and qnav/_data/sweeps, so an installed qnav (not editable) has its configs."""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).parent


class BuildWithConfigs(build_py):
    def run(self) -> None:
        super().run()
        for name in ("conf", "sweeps"):
            shutil.copytree(HERE / name, Path(self.build_lib) / "qnav" / "_data" / name, dirs_exist_ok=True)


setup(cmdclass={"build_py": BuildWithConfigs})
