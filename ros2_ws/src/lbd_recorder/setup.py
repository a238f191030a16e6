from setuptools import find_packages, setup

package_name = "lbd_recorder"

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
    description="Demonstrations on the robot: keyboard teleop, recording to rosbag2 MCAP bags, replay, recovery",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "record = lbd_recorder.record_node:main",
            "recover = lbd_recorder.recover:main",
            "teleop_keyboard = lbd_recorder.teleop_node:main",
            "replay = lbd_recorder.replay_node:main",
        ]
    },
)
