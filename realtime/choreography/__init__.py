"""Choosing a figure per bar (paper Section III): CSCC music features (`cscc`), measure-
model scoring (`scoring`), Viterbi decoders (`decoding`), the online fixed-lag decoder
(`online_decoder`) and the trained model as one object (`model`).
"""
