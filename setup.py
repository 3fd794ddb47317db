# Ship the repository's scenarios/ folder as the package swarmsim._scenarios and its analysis/
# folder (the pandas analysis layer) as swarmsim.analysis.
from pathlib import Path

from setuptools import find_namespace_packages, setup

scenario_dirs = sorted({p.parent for p in Path("scenarios").rglob("*.toml")} | {Path("scenarios")})
scenario_packages = [
    ".".join(("swarmsim._scenarios", *d.relative_to("scenarios").parts)) for d in scenario_dirs
]
setup(
    packages=find_namespace_packages(include=["swarmsim*"])
    + [
        "swarmsim.analysis" + p.removeprefix("analysis")
        for p in find_namespace_packages(include=["analysis*"])
    ]
    + scenario_packages,
    package_dir={"swarmsim._scenarios": "scenarios", "swarmsim.analysis": "analysis"},
    package_data={"swarmsim._scenarios": ["**/*.toml"]},
    include_package_data=True,
)
