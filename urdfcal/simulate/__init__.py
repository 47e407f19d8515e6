"""Simulated data: a seeded true robot and its noise, the eye-in-hand camera, ROS-bag recordings."""
