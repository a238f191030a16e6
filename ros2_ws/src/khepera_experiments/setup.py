from setuptools import find_packages, setup

package_name = "khepera_experiments"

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
    description="The thesis' experiments (chapters 3 and 5), one command each",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            # chapter 3 (anticipation and correction)
            # chapter 5 (Tolman comb)
        ],
    },
)
