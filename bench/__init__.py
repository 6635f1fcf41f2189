"""clshade's benchmarks: what accuracy costs in time, throughput against the
machine's limit and against peers, a whole frame against VTK, scaling and
per-stage costs.  Run `python -m bench --help`; results in bench/results/,
the report in bench/REPORT.md."""
import os

# numpy asks the kernel for transparent huge pages for large arrays.  Where
# huge pages are slow to fault in (seen in virtual machines), fresh memory
# then costs several times more: on the reference machine a new 66 MB array
# took 200-300 ms with huge pages and 25 ms without, once the process had
# freed and reallocated memory a few times (as repeated frames do).  The
# benchmarks run with numpy's switch off (unless it is set already); the
# environment record says which.
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")
