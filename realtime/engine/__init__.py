"""The live engine: audio blocks in, beats, bars, a committed figure per bar and pose
frames out to sinks. `sinks` is the protocol every output implements (PoseFrame,
BarInfo, BeatInfo, ShowInfo, Sink).
"""
