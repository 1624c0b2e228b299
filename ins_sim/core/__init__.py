"""The foundation: Earth models, rotations, units, the motion and IMU-data hand-offs, the
navigation state and error metrics. Imports nothing else of the project."""
