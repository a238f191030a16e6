# Left and right wheel speeds in Khepera speed units.
# 1 unit = 1 encoder pulse per 10 ms = 8 mm/s at the wheel rim (pulse = 0.08 mm).
# The robot accepts integers in -127..127; the thesis uses -20..20.
# Values are float64 so that the correction module can add fractional offsets;
# the robot (simulated or serial) rounds to the nearest integer when it executes them.
std_msgs/Header header
float64 left
float64 right
