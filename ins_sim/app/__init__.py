"""The application: scenarios (TOML), the single-run runner, Monte Carlo batches, consistency
statistics, reports and plots, benchmarks and the command line. The only layer that knows
``trajectories``, ``compensation`` and the rest of ``ins_sim`` together."""
