from setuptools import find_packages, setup

package_name = "khepera_learning"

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
    description="Feed-forward nets, ESNs, MPL, CMA-ES, model files and a campaign runner (pure numpy + pycma)",
    license="Apache-2.0",
)
