"""Robots: the Robot protocol, the simulated robot and the BeagleBone backend (built in the robot issue)."""
