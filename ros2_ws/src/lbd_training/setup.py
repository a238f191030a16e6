from glob import glob

from setuptools import find_packages, setup

package_name = "lbd_training"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml", "README.md"]),
        # chapter 4's shipped controllers (khepera_experiments ch4_models writes and checks them)
        (f"share/{package_name}/models", glob("models/*.npz") + glob("models/*.md")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Khepera stack developers",
    description="Training and evaluating controllers from demonstration bags (thesis chapter 4)",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "train = lbd_training.train:main",
            "evaluate = lbd_training.evaluate:main",
        ]
    },
)
