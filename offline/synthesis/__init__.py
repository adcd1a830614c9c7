"""`l2d synth`: choreograph and animate one piece of music with a trained model (`synth`)."""
