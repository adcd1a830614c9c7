"""Training the four models of the paper: measure GMM-HMMs (`measure_models`), exchangeable
figures (`exchangeable`), the figure n-gram (`transitions`), the dance-figure HMMs
(`figure_models`); `train` writes the model directory. `beat_activation` trains the beat
activation weights.
"""
