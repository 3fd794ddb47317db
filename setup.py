# Ship the repository's scenarios/ folder as the package swarmsim._scenarios.
from pathlib import Path

from setuptools import find_namespace_packages, setup

scenario_dirs = sorted({p.parent for p in Path("scenarios").rglob("*.toml")} | {Path("scenarios")})
scenario_packages = [
    ".".join(("swarmsim._scenarios", *d.relative_to("scenarios").parts)) for d in scenario_dirs
]
setup(
    packages=find_namespace_packages(include=["swarmsim*", "analysis*"]) + scenario_packages,
    package_dir={"swarmsim._scenarios": "scenarios"},
    package_data={"swarmsim._scenarios": ["**/*.toml"]},
    include_package_data=True,
)
