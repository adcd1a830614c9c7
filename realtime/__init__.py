"""learn2dance.realtime: the live engine and everything it needs at run time.

This package never imports the training stack (hmmlearn, scikit-learn): a show
machine can load a trained model directory and dance with numpy, scipy and the
output libraries alone. Shared foundations (errors, kinematics, model files, the
music features used both for training and live) live here so that `offline`
can depend on `realtime` and never the other way round.
"""

__version__ = "0.1.0"
