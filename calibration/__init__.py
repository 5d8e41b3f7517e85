"""calibration package of casco-robot."""
