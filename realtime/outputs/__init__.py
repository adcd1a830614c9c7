"""Outputs (sinks): OSC `/l2d` (`osc`), VMC and the humanoid bone map (`vmc`, `humanoid`),
the BVH recorder, video files (`video`) and the moderngl avatar: body (`avatar_body`),
camera, HUD (`hud`), `renderer`, GL contexts (`gl_backends`) and the window sink
(`avatar_sink`).
"""
