"""learn2dance.realtime: the live engine and everything it needs at run time.

One subpackage per pipeline stage, in data-flow order; a stage imports only the stages
before it (checked by import-linter, ``.importlinter``):

- ``audio``: audio files and live sources (ring buffer, sound card, file replay);
- ``beats``: onset front end, beat activation, causal beat / bar tracker, offline mode;
- ``motion``: kinematics, BVH, motion features, dance-figure HMMs and pose streams;
- ``choreography``: CSCC features, measure-model scoring, decoders, the trained model;
- ``engine``: the live loop (bar clock, figure commits, pose frames) and the sink protocol;
- ``outputs`` / ``control``: OSC, VMC, BVH recorder, video, renderer / OSC control in;
- ``cli``: the ``l2d`` command line.

Below them: ``errors`` (the exception family), ``modeldir`` (model directory files),
``paths`` (output path checks). This package never imports ``learn2dance.offline`` nor the
training stack (hmmlearn, scikit-learn): a show machine loads a trained model directory and
dances with the base install alone.
"""

__version__ = "0.1.0"
