"""Maps the card's top-level folders onto the ``flynerf`` namespace.

``onboard/``, ``ground/``, ``shared/`` and ``sim/`` install as ``flynerf.onboard`` and so on
(the bare names ``shared`` and ``ground`` are taken on PyPI). Everything else is in
pyproject.toml.
"""

from setuptools import find_packages, setup

FOLDERS = {
    "flynerf": "flynerf",
    "flynerf.onboard": "onboard",
    "flynerf.ground": "ground",
    "flynerf.shared": "shared",
    "flynerf.sim": "sim",
}

packages = []
for name, folder in FOLDERS.items():
    packages.append(name)
    packages.extend(f"{name}.{sub}" for sub in find_packages(folder))

setup(
    packages=packages,
    package_dir=FOLDERS,
    package_data={"flynerf.ground": ["evaluator/models/*", "evaluator/models/*/*"]},
)
