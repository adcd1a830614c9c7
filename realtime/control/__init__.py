"""Control in: the OSC control server (`server`) that turns `/l2d/...` messages into engine
commands.
"""
