"""Evaluation the paper's way: assessment levels, APS and cross-validation
(`choreography`), motion metrics (`motion_metrics`), plots (`plots`).
"""
