"""Offline training and evaluation of controllers from demonstration bags (thesis chapter 4).

The robot side (teleop, recorder, replay, recovery) is lbd_recorder, which this package reads
bags with; this one adds what needs the simulator and the learning core."""
