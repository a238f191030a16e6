# State of the anticipation/correction pipeline (thesis chapter 3, Algorithm 3.1),
# published by the correction node once per control step, stamped like the step's
# sensor reading (the proximity message the controller answered).
std_msgs/Header header

# Heading change that the anticipation module predicted for the step that just ended,
# and the one the robot's orientation sensor observed over it, rad per control step,
# counter-clockwise positive. NaN when the step had none (first step, lost message).
float64 predicted_heading_change
float64 observed_heading_change

# observed - predicted, rad per step. Positive: the robot turned more to the left than
# predicted (left wheel slow), which raises alpha_left; negative raises alpha_right.
float64 error

# True when |error| exceeded epsilon this step, so one alpha changed.
bool updated

# Correction offsets added to the controller's command, speed units, each in [0, 1]
# (Algorithm 3.1; 1 unit = 8 mm/s, the size of the thesis' calibration disturbance).
float64 alpha_left
float64 alpha_right

# The controller's desired command and the corrected command sent to the robot
# (desired + alpha, clamped to the speed limit), speed units.
float64 desired_left
float64 desired_right
float64 corrected_left
float64 corrected_right
