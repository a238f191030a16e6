# The eight Khepera II infra-red proximity sensors, one reading.
# Order is the robot's own read-out order (K-Team manual section 6.2, command N):
#   0 left (90 deg), 1 front-left (45), 2 front (10), 3 front (-10),
#   4 front-right (-45), 5 right (-90), 6 rear right (-170), 7 rear left (170);
#   angles counter-clockwise from the robot's heading.
std_msgs/Header header

# Raw reflected-light values as the robot reports them: 0..1023, higher = closer.
uint16[8] raw

# Calibrated range to the obstacle in metres, from the manual's value-distance curve
# (section 3.1.8) inverted; +inf where the reading is at or below the no-obstacle
# floor (nothing in range).
float32[8] range_m
