"""The benchmark grid: suites and scenario files, cells, executors, the results file."""
