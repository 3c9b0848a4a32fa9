"""Questions asked of many runs: basin maps, sweeps, solver accuracy, speed, run comparison,
the paper's figures."""
