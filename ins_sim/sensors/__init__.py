"""Inertial sensors: physics-level dithered ring laser gyros, dither stripping, analytic models."""
