"""Benchmark and evaluation scripts: run each as `python -m tests.benchmarks.NAME --help`
from the repository root.
"""
