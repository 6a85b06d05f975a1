"""The HAPs-SAR system model of the paper: parameters, atmosphere, geometry, coverage, SAR data rate and SNR, link budget, propulsion, solar harvest, battery and constraint evaluation (ROS-free)."""
