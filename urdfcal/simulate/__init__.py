"""Simulated data: a seeded true robot and its noise, the eye-in-hand camera, touch-probe
contact rows, ROS-bag recordings."""
