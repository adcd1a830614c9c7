"""Beats and bars: the onset front end (`frontend`), the learned beat activation
(`activation`, weights in `*.npz`), the causal tracker (`tracker`), its offline look-ahead
mode (`offline`) and synthetic test tracks (`synthetic`).
"""
