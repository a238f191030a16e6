# rosdep keys for the libraries this workspace installs from PyPI (scripts/setup.sh, with
# the versions pinned in requirements.txt and requirements-ray.txt): the package.xml files
# declare them by these keys, so `rosdep install` gets the same distributions rather than an
# OS package of another version. Add them to rosdep with
#   echo "yaml file://$PWD/rosdep/python.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-khepera.list
#   rosdep update
# scripts/check_imports.py maps import names to these keys; tests/test_declared_imports.py
# checks that every key it uses is defined here.

python3-cma-pip:
  debian:
    pip:
      packages: [cma]
  fedora:
    pip:
      packages: [cma]
  ubuntu:
    pip:
      packages: [cma]
python3-foxglove-sdk-pip:
  debian:
    pip:
      packages: [foxglove-sdk]
  fedora:
    pip:
      packages: [foxglove-sdk]
  ubuntu:
    pip:
      packages: [foxglove-sdk]
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  fedora:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-neat-python-pip:
  debian:
    pip:
      packages: [neat-python]
  fedora:
    pip:
      packages: [neat-python]
  ubuntu:
    pip:
      packages: [neat-python]
python3-numba-pip:
  debian:
    pip:
      packages: [numba]
  fedora:
    pip:
      packages: [numba]
  ubuntu:
    pip:
      packages: [numba]
python3-pymunk-pip:
  debian:
    pip:
      packages: [pymunk]
  fedora:
    pip:
      packages: [pymunk]
  ubuntu:
    pip:
      packages: [pymunk]
python3-ray-pip:
  debian:
    pip:
      packages: [ray]
  fedora:
    pip:
      packages: [ray]
  ubuntu:
    pip:
      packages: [ray]
python3-rosbags-pip:
  debian:
    pip:
      packages: [rosbags]
  fedora:
    pip:
      packages: [rosbags]
  ubuntu:
    pip:
      packages: [rosbags]
python3-threadpoolctl-pip:
  debian:
    pip:
      packages: [threadpoolctl]
  fedora:
    pip:
      packages: [threadpoolctl]
  ubuntu:
    pip:
      packages: [threadpoolctl]
python3-websockets-pip:
  debian:
    pip:
      packages: [websockets]
  fedora:
    pip:
      packages: [websockets]
  ubuntu:
    pip:
      packages: [websockets]
