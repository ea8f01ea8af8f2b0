"""Runs off the robot: route planner, mission service, telemetry store, operator CLI."""
