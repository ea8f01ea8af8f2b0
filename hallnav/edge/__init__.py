"""Runs on the robot: camera, perception runtime, safety, local control, drive, the edge node."""
