"""Package discovery: `vio_gym/` and `adapters/` (imported as `vio_gym_adapters`).

The adapters folder keeps the layout of the design document while its import name avoids
the bare word `adapters`, which another distribution on the index already owns.
"""

from setuptools import find_packages, setup

adapter_packages = ["vio_gym_adapters"] + [
    "vio_gym_adapters." + name for name in find_packages(where="adapters")
]

setup(
    packages=find_packages(include=["vio_gym", "vio_gym.*"]) + adapter_packages,
    package_dir={"vio_gym_adapters": "adapters"},
)
