"""execution package of casco-robot."""
