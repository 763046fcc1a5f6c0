"""Benchmarks: run on demand with ``python -m pytest -m benchmark -s tests/benchmarks``.
They print figures and assert nothing about speed."""
