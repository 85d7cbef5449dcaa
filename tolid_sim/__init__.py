"""tolid-sim: simulated camera-LiDAR corpora."""

__version__ = "0.1.0"
