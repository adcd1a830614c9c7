"""Outputs (sinks): OSC `/l2d` (`osc`), VMC and the humanoid bone map (`vmc`, `humanoid`), the BVH recorder, video files and the moderngl renderer."""
