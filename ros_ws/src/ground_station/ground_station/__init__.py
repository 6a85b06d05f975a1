"""Ground station: real-time C8 monitor, range compression, PFA and backprojection imaging, image quality;
the ground_station node."""
