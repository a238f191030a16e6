from setuptools import find_packages, setup

package_name = "khepera_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["worlds/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml", "README.md"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Khepera stack developers",
    description="Khepera II robot model, worlds and the Tolman comb, odometry, message conversions and node helpers shared by sim, batch engine, driver and learning nodes",
    license="Apache-2.0",
)
