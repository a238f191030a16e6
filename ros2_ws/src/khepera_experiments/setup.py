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
            "ch3_table31 = khepera_experiments.ch3_cli:main_table31",
            "ch3_table32 = khepera_experiments.ch3_cli:main_table32",
            "ch3_anticipation = khepera_experiments.ch3_cli:main_anticipation",
            "ch3_goforward = khepera_experiments.ch3_cli:main_goforward",
            "ch3_disturbed = khepera_experiments.ch3_cli:main_disturbed",
            "ch3_models = khepera_experiments.ch3_cli:main_models",
            "ch3_sweep = khepera_experiments.ch3_sweep:main",
            # chapter 4 (learning by demonstration)
            "ch4_table43 = khepera_experiments.ch4_table43:main",
            "ch4_table44 = khepera_experiments.ch4_table44:main",
            "ch4_dagger = khepera_experiments.ch4_dagger:main",
            "ch4_teacher = khepera_experiments.ch4_teacher:main",
            "ch4_models = khepera_experiments.ch4_models:main",
            "ch4_mpl = khepera_experiments.ch4_mpl:main",
            # chapter 5 (Tolman comb)
            "ch5_evolve = khepera_experiments.ch5_cli:main_evolve",
            "ch5_eval = khepera_experiments.ch5_eval:main",
            "ch5_table55 = khepera_experiments.ch5_cli:main_table55",
            "ch5_kstudy = khepera_experiments.ch5_cli:main_kstudy",
            "ch5_nstudy = khepera_experiments.ch5_cli:main_nstudy",
            "ch5_counting = khepera_experiments.ch5_counting:main",
            "ch5_gates = khepera_experiments.ch5_gates:main",
            "ch5_chapter = khepera_experiments.ch5_chapter:main",
            "ch5_memory = khepera_experiments.ch5_memory:main",
            "ch5_imitate = khepera_experiments.ch5_imitate:main",
        ],
    },
)
