//! Benchmark metrics (MAE, < 0.6 m, < 3-interval) exactly as the aerial MVS papers compute them.
