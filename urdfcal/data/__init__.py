"""Measured data: the measurements CSV, ROS-bag extraction and decoding, the cell geometry file."""
