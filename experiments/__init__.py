"""experiments package of casco-robot."""
