"""Audio in: file reading (`files`), whole-signal resampling with soxr (`resample`) and the
live sources (`sources`: ring buffer, sound card, file replay, stream resampling). The first
stage of the live pipeline.
"""
