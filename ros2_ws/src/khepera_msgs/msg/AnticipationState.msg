# State of the anticipation/correction pipeline (thesis chapter 3, Algorithm 3.1),
# published once per control step.
std_msgs/Header header

# Heading change that the anticipation module predicted for the last executed
# command, and the heading change observed by the robot's orientation sensor, in rad
# per control step (counter-clockwise positive).
float64 predicted_heading_change
float64 observed_heading_change

# observed - predicted, rad per step (the sign drives which wheel is corrected).
float64 error

# Correction offsets added to the controller's command, normalised to [0, 1]
# (Algorithm 3.1); multiply by the speed limit to get speed units.
float64 alpha_left
float64 alpha_right
