# Observed change of the robot's heading over one control period.
# From the simulator's ground truth (simulated compass) or, on the real robot, from the
# camera landmark tracker (thesis section 3.6.3).
std_msgs/Header header

# Heading change since the previous message, rad, counter-clockwise positive.
float64 delta_rad

# Time covered by delta_rad, seconds.
float64 period_s
