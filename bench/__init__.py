"""clshade's benchmarks: what accuracy costs in time, throughput against the
machine's limit and against peers, a whole frame against VTK and moderngl,
scaling, the rasterizers, per-stage costs and start-up.  Run `python -m bench
--help`; results in bench/results/, the report in bench/REPORT.md.

The bench sets no environment variable: it measures what a plain
`import clshade` gives a user (the environment record says what was set)."""
