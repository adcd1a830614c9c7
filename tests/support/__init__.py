"""Test fakes and fixtures shared by the test modules and benchmarks, in one place."""
