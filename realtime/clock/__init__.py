"""External bar clocks: Ableton Link and MIDI clock (``l2d live --clock``)."""
