"""Live views of the robot for Foxglove (and RViz-style tools)."""
