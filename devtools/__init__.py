"""Helpers shared by the tests and the benchmarks: real demcal processes (API, worker, admin) on a throw-away
database, and concurrent HTTP polling. Not installed with demcal."""
