"""tolid-sim: simulated camera-LiDAR corpora."""
