"""Package discovery: `vio_gym/`, `adapters/` (imported as `vio_gym_adapters`) and
`scenarios/` (installed as `vio_gym.scenarios`).

The adapters folder keeps the layout of the design document while its import name avoids
the bare word `adapters`, which another distribution on the index already owns. The
scenarios folder keeps its place at the top of the tree and ships in the wheel, so a
regular install has the bundled scenarios and the paper's level tables (`levels: paper`).
"""

from setuptools import find_packages, setup

adapter_packages = ["vio_gym_adapters"] + [
    "vio_gym_adapters." + name for name in find_packages(where="adapters")
]

setup(
    # the data folders (scenarios, level tables, external specs) are packages too, so the
    # wheel carries their files (package-data "*.yaml") without setuptools' ambiguity
    packages=find_packages(include=["vio_gym", "vio_gym.*"]) + adapter_packages
    + ["vio_gym.scenarios", "vio_gym.scenarios.levels", "vio_gym_adapters.external.specs"],
    package_dir={"vio_gym_adapters": "adapters", "vio_gym.scenarios": "scenarios"},
)
