from setuptools import find_packages, setup

package_name = "khepera_viz"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml", "README.md"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Khepera stack developers",
    description="Live views: the robot's ROS 2 topics served to Foxglove over its WebSocket protocol",
    license="Apache-2.0",
    entry_points={"console_scripts": ["foxglove = khepera_viz.foxglove_node:main"]},
)
