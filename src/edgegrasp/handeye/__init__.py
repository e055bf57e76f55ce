"""Hand-eye calibration: the camera's pose relative to the robot, with an honest error report."""
