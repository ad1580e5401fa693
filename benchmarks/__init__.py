"""lcewarp's benchmark suite: named cases (benchmarks.cases), one runner (python -m benchmarks.run) and the
profilers (benchmarks.profile). See benchmarks/README.md."""
