from setuptools import find_packages, setup

package_name = "anticipation"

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
    description="Controllers and the anticipation/correction pipeline (thesis chapter 3)",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "controller = anticipation.controller_node:main",
            "predictor = anticipation.predictor_node:main",
            "correction = anticipation.correction_node:main",
        ]
    },
)
