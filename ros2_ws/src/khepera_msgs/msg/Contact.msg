# Whether the simulated robot was stopped by an obstacle during the last control step
# (its commanded arc was blocked at one of the physics substeps), stamped with the
# simulated time of the step so that it lines up with the other topics in a bag.
std_msgs/Header header
bool in_contact
