"""Audio in: file reading (`files`) and the live sources (`sources`: ring buffer, sound card, file replay, resampling). The first stage of the live pipeline."""
