from setuptools import find_packages, setup

package_name = "khepera_ros2cli"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml", "README.md"]),
        (f"share/{package_name}/launch", ["launch/sim_pipeline.yaml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Khepera stack developers",
    description="The ros2 command's topic, node, param, service, interface, bag and launch verbs on rclpy, "
    "for machines without ros2cli",
    license="Apache-2.0",
    entry_points={"console_scripts": ["bringup = khepera_ros2cli.bringup:main"]},
)
