"""casco-robot: cascade-aware soft-collision motion planning for a Franka arm."""

__version__ = "0.1.0"
