"""risk package of casco-robot."""
