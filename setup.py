"""crosshand: cross-embodiment particle world models for dexterous manipulation.

Every package installs under one import root: the folders `robots/ sim/ learn/ plan/ real/
diagnose/` at the top of the repository become `crosshand.robots`, `crosshand.sim`, ... (so no
generic top-level name such as `sim` or `robots` lands in site-packages), and `crosshand/` holds
the base layer (`crosshand.core`) and the CLI on top.

Exact versions for CI live in constraints.txt; the ranges here are what the code supports.
"""
from setuptools import find_packages, setup

SUBPACKAGE_DIRS = ("robots", "sim", "learn", "plan", "real", "diagnose")

packages = find_packages(include=["crosshand", "crosshand.*"])
package_dir = {"crosshand": "crosshand"}
for folder in SUBPACKAGE_DIRS:
    root = f"crosshand.{folder}"
    package_dir[root] = folder
    packages += [root] + [f"{root}.{p}" for p in find_packages(where=folder)]

setup(
    name="crosshand",
    version="0.1.0",
    description="Cross-embodiment world models for dexterous manipulation (MLS-MPM + SAPIEN data, "
    "graph-network dynamics)",
    python_requires=">=3.10",
    packages=packages,
    package_dir=package_dir,
    # The hand URDFs and meshes ship with the package (licences and provenance beside them).
    package_data={"crosshand.robots": ["assets/**/*", "README.md"],
                  "crosshand.sim": ["**/README.md"]},
    install_requires=[
        "numpy>=1.24,<2",  # taichi 1.7 and sapien 3.0 wheels are built against numpy 1.x
        "torch>=2.3,<3",
        "taichi>=1.7.1,<1.8",
        "sapien>=3.0.0,<3.1",
        "warp-lang>=1.5,<2",
        "pytorch-kinematics>=0.7,<0.11",
        "trimesh>=4.0,<6",
        "coacd>=1.0.5,<2",
        "fpsample>=0.3.3,<2",
        "h5py>=3.9,<4",
        "draccus>=0.10,<0.12",
        "rich>=13,<16",
        "matplotlib>=3.7,<4",
        "pillow>=9",
        "scipy>=1.11,<2",
        "pyyaml>=6,<7",
        "lxml>=4.9,<7",
        "ray>=2.9,<3",
        "geomloss>=0.2.6,<0.4",      # Sinkhorn EMD while planning
        "cma>=3.3,<5",               # CMA-ES fits in diagnosis
        "plotly>=5,<8",              # self-contained interactive diagnosis reports
        "opencv-python>=4.8,<5",     # ChArUco calibration (sapien needs it too)
    ],
    extras_require={
        "dev": ["pytest>=8,<10", "pytest-timeout>=2.2,<3", "pytest-xdist>=3.5,<4"],
        # Robot and camera SDKs, imported only inside their drivers when a driver connects.
        "hardware": ["xarm-python-sdk>=1.13", "pyserial>=3.5", "pyrealsense2>=2.54"],
        # Octree screened Poisson for object perception (a grid Poisson solver is built in).
        "perception": ["open3d>=0.18"],
    },
    entry_points={
        "console_scripts": ["crosshand=crosshand.cli:main"],
        # Out-of-tree plug-ins register here; see sim/materials/README.md and sim/effects/README.md.
        "crosshand.materials": [],
        "crosshand.effects": [],
        "crosshand.hands": [],
    },
)
