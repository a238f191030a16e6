"""What the simulator, the serial driver and the learning nodes share: the Khepera II
robot model and its constants, the exact arc kinematics, wheel odometry, the IR curve,
message conversions and QoS, node start-up and declared, validated parameters.

No simulation here (no pymunk, no numba): a lab driving a real robot installs this,
khepera_protocol and khepera_driver only."""
