import glob

from setuptools import find_packages, setup

package_name = "khepera_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml", "README.md"]),
        (f"share/{package_name}/doc", sorted(glob.glob("doc/*.md"))),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Khepera stack developers",
    description="Simulated Khepera II and its ROS 2 node",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim = khepera_sim.sim_node:main",
            "serial_emulator = khepera_sim.serial_emulator_node:main",
        ],
    },
)
