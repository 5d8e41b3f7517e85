"""perception package of casco-robot."""
