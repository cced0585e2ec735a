//! Benchmarks and soak runs that report figures: jitter vs cyclictest, cut latency, bridge overhead, simulator speed, evaluation grid.
