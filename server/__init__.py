"""The service on the robot and the cpgbot command line."""
